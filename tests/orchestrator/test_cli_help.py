"""``tentacle --help``: readable placeholders, -h, --version, examples, exit statuses; and
``check`` telling what is wrong in the form asked for (one JSON document with --json)."""

from __future__ import annotations

import json
import re
import tomllib
from pathlib import Path

import pytest

from tests.testing.cli import run

ROOT = Path(__file__).resolve().parents[2]
COMMANDS = [
    [],
    ["run"],
    ["resume"],
    ["check"],
    ["demo"],
    ["version"],
    ["results"],
    *[["results", c] for c in ("list", "show", "trial", "best", "export", "plot", "rescore")],
    ["estimator"],
    *[["estimator", c] for c in ("train", "evaluate", "info", "reproduce")],
    ["twin"],
    ["twin", "sweep"],
    ["twin", "dataset"],
    ["label"],
    ["sim"],
    ["sim", "serve"],
]


@pytest.fixture(autouse=True)
def wide(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("COLUMNS", "120")  # help is laid out as a table: give it room


@pytest.mark.parametrize("path", COMMANDS, ids=[" ".join(c) or "tentacle" for c in COMMANDS])
def test_help_has_readable_placeholders_and_h_works(
    capsys: pytest.CaptureFixture[str], path: list[str]
) -> None:
    code, out, _ = run(capsys, *path, "--help")
    assert code == 0 and "Usage: tentacle" in out
    for typer_style in ("<bool>", "{", "}", "<list[", "<path>", "<str>", "<int>"):
        assert typer_style not in out, f"{typer_style!r} in the help of {path}"
    usage = next(line for line in out.splitlines() if "Usage:" in line)
    assert usage.strip().startswith(" ".join(["Usage: tentacle", *path]))
    assert re.search(r"--help\s+-h\s+Show this message", out)
    assert run(capsys, *path, "-h")[1] == out  # -h is --help


def test_version_is_the_installed_package_version(capsys: pytest.CaptureFixture[str]) -> None:
    version = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    assert run(capsys, "--version") == (0, f"tentacle {version}\n", "")


def test_main_commands_show_examples_and_exit_statuses(
    capsys: pytest.CaptureFixture[str],
) -> None:
    _, out, _ = run(capsys, "--help")
    assert "Examples:" in out and "tentacle run my-campaign.yaml" in out
    assert "130 stopped by Ctrl-C" in " ".join(out.split())
    _, out, _ = run(capsys, "run", "--help")
    assert "tentacle run campaigns/dry-run.yaml" in out
    assert "2 bad input" in out and "130 Ctrl-C" in out
    for path, example in (
        (["resume"], "tentacle resume dry-run"),
        (["check"], "tentacle check campaigns/dragonskin.yaml"),
        (["results", "show"], "tentacle results show dry-run"),
        (["results", "export"], "tentacle results export dry-run --out trials.parquet"),
    ):
        assert example in run(capsys, *path, "--help")[1], path
    # The usage line names the argument as a manual does: FILE, NAME, DATASETS...
    assert "Usage: tentacle run [OPTIONS] FILE" in run(capsys, "run", "-h")[1]
    assert "DATASETS..." in run(capsys, "estimator", "train", "-h")[1]


def test_check_json_on_a_bad_file_is_one_document_with_the_errors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nbudgett: {max_trials: 3}\n")
    code, out, err = run(capsys, "check", str(bad), "--json")
    assert code == 2
    doc = json.loads(out)  # exactly one JSON document on stdout
    assert doc["file"] == str(bad) and doc["valid"] is False
    assert f"{bad}:2: budgett: unknown key; did you mean 'budget'?" in doc["errors"][-1]
    assert any("rig: required field is missing" in e for e in doc["errors"])
    assert "did you mean 'budget'" in err  # and the person at the terminal is told too


@pytest.mark.slow
def test_a_failed_rig_check_is_not_called_a_failed_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # The simulated board goes away at once and never comes back.
    text = (ROOT / "campaigns" / "dry-run.yaml").read_text()
    path = tmp_path / "gone.yaml"
    path.write_text(text.replace("seed=1", "seed=1&disconnect_after=0"))
    code, out, err = run(capsys, "check", str(path), "--rig")
    assert code == 1
    assert "rig check failed: rig sim://dragonskin" in err and "run failed" not in err
    code, out, _ = run(capsys, "check", str(path), "--rig", "--json")
    doc = json.loads(out)
    assert code == 1 and doc["valid"] is True and doc["rig"]["ok"] is False
    assert "PortLostError" in doc["rig"]["error"]
