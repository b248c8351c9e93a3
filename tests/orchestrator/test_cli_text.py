"""What the CLI prints: never hard-wrapped (whatever COLUMNS and the temp path), user text literal.

The truths are the strings the test itself chose (a path, a campaign name with brackets) and
the fact that one message is one line: the CLI must print them back exactly as given.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest

from orchestrator.store import Store
from tests.testing.cli import run

ROOT = Path(__file__).resolve().parents[2]


def deep(base: Path, depth: int) -> Path:
    """A folder ``depth`` characters below ``base``: the break of an 80- or 40-column wrap
    then falls at every place in the message as ``depth`` varies."""
    folder = base / ("d" * depth)
    folder.mkdir(parents=True, exist_ok=True)
    return folder


@pytest.mark.parametrize("columns", ["40", "80"])
def test_error_messages_are_one_line_whatever_the_width_and_path(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    columns: str,
) -> None:
    monkeypatch.setenv("COLUMNS", columns)
    for depth in range(1, 90, 7):
        missing = deep(tmp_path, depth) / "nothing-here.db"
        code, out, err = run(capsys, "results", "list", "--db", str(missing))
        assert code == 2 and out == ""
        assert err.count("\n") == 1, err  # one message, one line
        assert f"no database at {missing} (run a campaign first" in err


def test_check_prints_paths_and_hashes_unbroken(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("COLUMNS", "40")
    folder = deep(tmp_path, 60)
    path = folder / "dry-run.yaml"
    shutil.copy(ROOT / "campaigns" / "dry-run.yaml", path)
    code, _, err = run(capsys, "check", str(path))
    assert code == 0, err
    assert f"ok: {path} is a valid campaign 'dry-run'\n" in err
    assert re.search(r"^  estimator_hash: [0-9a-f]{64}$", err, re.M), err
    assert re.search(r"^  config_hash: [0-9a-f]{64}$", err, re.M), err
    code, out, _ = run(capsys, "check", str(path), "--json")
    assert code == 0 and json.loads(out)["file"] == str(path)


def test_brackets_and_colons_in_user_text_are_printed_as_given(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    # A closing tag with nothing open is a MarkupError if read as rich markup.
    code, out, err = run(capsys, "run", "[/bold]x.yaml")
    assert code == 2 and out == ""
    assert "[/bold]x.yaml: campaign file not found" in err
    db = tmp_path / "results.db"
    Store.open(f"sqlite:///{db}").close()
    code, _, err = run(capsys, "results", "show", "[red]zz[/red]", "--db", str(db))
    assert code == 2 and "no campaign named '[red]zz[/red]'" in err
    # A table's title quoting the user: not markup, no emoji (laid out to the table's width,
    # it may wrap, so the spaces are taken out before comparing).
    odd = tmp_path / "[blink]lab :boom:"
    odd.mkdir()
    Store.open(f"sqlite:///{odd / 'results.db'}").close()
    code, out, _ = run(capsys, "results", "list", "--db", str(odd / "results.db"))
    assert code == 0 and "[blink]lab:boom:/results.db" in re.sub(r"\s+", "", out)
    # A file in a folder whose name is markup and an emoji code: the ok line names it exactly.
    folder = tmp_path / "[bold]runs :smile:"
    folder.mkdir()
    path = folder / "dry-run.yaml"
    shutil.copy(ROOT / "campaigns" / "dry-run.yaml", path)
    code, _, err = run(capsys, "check", str(path))
    assert code == 0, err
    assert f"ok: {path} is a valid campaign" in err
