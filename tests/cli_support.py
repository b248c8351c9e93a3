"""Running the ``tentacle`` CLI in-process for a test: exit status, stdout and stderr."""

from __future__ import annotations

import pytest

from orchestrator.cli import main


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    """``tentacle ARGV...`` in this process; what it printed before is discarded."""
    capsys.readouterr()
    try:
        main(list(argv))
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    out, err = capsys.readouterr()
    return code, out, err
