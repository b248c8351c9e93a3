"""Bad input refused: a short campaign file to break, the CLI run as a subprocess, and the
check that a refused command exits 2 with its words, no traceback and nothing written."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from tests.testing.campaign import campaign_yaml
from tests.testing.cli import run, run_tentacle

# What running the CLI in this process takes: its output captured, its folder and width set.
InProcess = tuple[pytest.CaptureFixture[str], pytest.MonkeyPatch]


def campaign(**sections: Any) -> str:
    """A short campaign to break (two trials into ``sqlite:///r.db``), ``sections`` merged in
    as ``write_campaign`` merges them."""
    spec: dict[str, Any] = {
        "name": "bad-input",
        "rig": {"port": "sim://dragonskin?seed=1", "sample_rate_hz": 500},
        "protocol": {"settle_s": 0, "warmup_cycles": 1, "measured_cycles": 5, "rest_s": 0},
        "budget": {"max_trials": 2},
        "database": "sqlite:///r.db",
    }
    for key, value in sections.items():
        both_dicts = isinstance(value, dict) and isinstance(spec.get(key), dict)
        spec[key] = {**spec[key], **value} if both_dicts else value
    return campaign_yaml(bare=True, **spec)


CAMPAIGN = campaign()


def exit_out_err(
    *args: str, cwd: Path, timeout: float = 120, here: InProcess | None = None
) -> tuple[int, str, str]:
    """Run the CLI 80 columns wide, as a subprocess or, given ``here`` (capsys, monkeypatch),
    its ``main`` in this process; (exit status, stdout, stderr with rich's wrapping undone)."""
    if here is None:
        done = run_tentacle(*args, cwd=cwd, timeout=timeout, columns="80")
        code, out, err = done.returncode, done.stdout, done.stderr
    else:
        capsys, monkeypatch = here
        monkeypatch.chdir(cwd)
        monkeypatch.setenv("COLUMNS", "80")
        code, out, err = run(capsys, *args)
    return code, out, " ".join(err.split())


def listing(folder: Path) -> list[str]:
    """Every path below ``folder``, relative to it, sorted."""
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def refused(args: list[str], folder: Path, *expected: str, here: InProcess | None = None) -> str:
    """Assert the command exits 2 with the expected words, no traceback, nothing written
    (``here``: run in this process, as ``exit_out_err`` does)."""
    before = listing(folder)
    rc, out, err = exit_out_err(*args, cwd=folder, here=here)
    assert rc == 2, err
    assert "Traceback" not in err and out == ""
    for words in expected:
        assert words in err, err
    assert listing(folder) == before
    return err
