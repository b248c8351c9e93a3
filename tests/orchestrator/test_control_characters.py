"""A name holding a control character is refused where it comes in: exit 2, one `error:`
line naming the field or option (the character shown escaped, never raw), nothing written.

Every boundary a user names something at: the campaign file's name, rig.port,
rigs.overrides (a key and a port) and database, and the command line's --worker, --rig and
--db. Every kind of character a terminal or a log acts on: ESC (a screen-clearing
sequence), newline (a forged log line), NUL, DEL, a C1 control (CSI, U+009B) and the
Unicode line and paragraph separators. Driven as a user drives it: the program's exit
status and stderr 40 columns wide, the folder listed before and after. Each boundary is
met once by the real program as a subprocess (with ESC, the sequence a terminal acts on);
every character is also given to the same ``main`` in this process, the same argv and
COLUMNS (a subprocess each would start the program 70 times over).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.testing.campaign import campaign_yaml
from tests.testing.cli import run as run_in_process
from tests.testing.cli import run_tentacle

CHARACTERS = {
    "ESC": "\x1b[2J",
    "newline": "\nINFO forged line",
    "NUL": "\x00",
    "DEL": "\x7f",
    "C1": "\x9b",
    "line separator": "\u2028",
    "paragraph separator": "\u2029",
}
CONTROL = {chr(c) for c in [*range(0x20), *range(0x7F, 0xA0)]} | {"\u2028", "\u2029"}

PLAIN = {
    "name": "cc",
    "port": "sim://dragonskin?seed=3",
    "database": "sqlite:///r.db",
    "key": "tank-b",
    "override_port": "/dev/ttyACM1",
}


def campaign(**bad: str) -> str:
    """A one-trial campaign with the names in ``bad`` (YAML escapes what it must)."""
    names = PLAIN | bad
    return campaign_yaml(
        name=names["name"],
        rig={"port": names["port"]},
        objective=None,
        optimiser=None,
        protocol={"measured_cycles": 3},
        budget={"max_trials": 1},
        failure_budget=None,
        database=names["database"],
        rigs={"overrides": {names["key"]: {"port": names["override_port"]}}},
    )


# The character each boundary is sent as by the real program as a subprocess; the others
# reach the same ``main`` in this process.
AS_A_SUBPROCESS = "ESC"


def tentacle(
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    kind: str,
    *args: str,
    cwd: Path,
) -> tuple[int, str, str]:
    """``tentacle ARGS`` in ``cwd``, 40 columns wide, for the character ``kind``."""
    if kind == AS_A_SUBPROCESS:
        done = run_tentacle(*args, cwd=cwd, timeout=180, columns="40")
        return done.returncode, done.stdout, done.stderr
    monkeypatch.chdir(cwd)
    monkeypatch.setenv("COLUMNS", "40")
    return run_in_process(capsys, *args)


def assert_refused(code: int, err: str, field: str, before: set[str], folder: Path) -> None:
    assert code == 2, err
    lines = err.rstrip("\n").split("\n")
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert field in lines[0], err
    assert not CONTROL & set(lines[0]), err  # shown escaped: the terminal acts on none
    assert {p.name for p in folder.iterdir()} == before  # no database, no log


# (field in the campaign file, what the error names)
FILE_FIELDS = [
    ("name", "name"),
    ("port", "rig.port"),
    ("key", "rigs.overrides["),
    ("override_port", "rigs.overrides.tank-b.port"),
    ("database", "database"),
]


@pytest.mark.parametrize("kind", CHARACTERS)
@pytest.mark.parametrize(("field", "named"), FILE_FIELDS, ids=[f for f, _ in FILE_FIELDS])
def test_the_campaign_file_refuses_it(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    field: str,
    named: str,
    kind: str,
) -> None:
    path = tmp_path / "c.yaml"
    path.write_text(campaign(**{field: PLAIN[field] + CHARACTERS[kind] + "x"}), encoding="utf-8")
    before = {p.name for p in tmp_path.iterdir()}
    code, _, err = tentacle(capsys, monkeypatch, kind, "run", "c.yaml", cwd=tmp_path)
    assert_refused(code, err, "c.yaml:", before, tmp_path)
    assert f": {named}" in err
    # The name's own rule (letters, digits, '_-.') is stricter still and says so.
    assert "control character" in err or field == "name"


# (command line, the option holding the name)
OPTIONS = [
    (["run", "c.yaml", "--worker"], "--worker"),
    (["run", "c.yaml", "--rig"], "--rig"),
    (["run", "c.yaml", "--db"], "--db"),
    (["results", "list", "--db"], "--db"),
    (["serve", "--db"], "--db"),
]


@pytest.mark.parametrize("kind", CHARACTERS)
@pytest.mark.parametrize(("argv", "option"), OPTIONS, ids=[" ".join(a) for a, _ in OPTIONS])
def test_the_command_line_refuses_it(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    argv: list[str],
    option: str,
    kind: str,
) -> None:
    (tmp_path / "c.yaml").write_text(campaign(), encoding="utf-8")
    before = {p.name for p in tmp_path.iterdir()}
    value = "tank" + CHARACTERS[kind] + "a"
    # (No shell can pass a NUL in an argument: NUL is never the subprocess's character.)
    code, _, err = tentacle(capsys, monkeypatch, kind, *argv, value, cwd=tmp_path)
    assert_refused(code, err, f"error: {option} ", before, tmp_path)
    assert "control character" in err
