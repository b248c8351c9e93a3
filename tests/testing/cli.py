"""The ``tentacle`` CLI run for a test: in this process, or as a real subprocess."""

from __future__ import annotations

import fcntl
import json
import os
import pty
import re
import struct
import subprocess
import sys
import termios
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[2]
# Piped output is sized to 200 columns unless a test asks for another width.
WIDE = "200"


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    """``tentacle ARGV...`` in this process; what it printed before is discarded."""
    from orchestrator.cli import main  # here: a test that only starts subprocesses skips it

    capsys.readouterr()
    try:
        main(list(argv))
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


def run_json(capsys: pytest.CaptureFixture[str], *argv: str) -> dict[str, Any]:
    """``run`` with ``--json``: it must succeed and print exactly one JSON document."""
    code, out, err = run(capsys, *argv, "--json")
    assert code == 0, err
    return json.loads(out)  # type: ignore[no-any-return]


def env(columns: str = WIDE) -> dict[str, str]:
    """This environment, with the worktree's code first and the terminal ``columns`` wide.

    ``PYTHONFAULTHANDLER``: a subprocess that dies of a fatal signal (SIGSEGV, SIGABRT, ...)
    prints every thread's Python stack to its stderr first, which the test's failure shows
    (a rare SIGSEGV of ``tentacle run`` on a second Ctrl-C left nothing else to go on)."""
    return dict(os.environ, PYTHONPATH=str(REPO), COLUMNS=columns, PYTHONFAULTHANDLER="1")


def command(*args: str) -> list[str]:
    return [sys.executable, "-m", "orchestrator", *args]


def tentacle(
    *args: str, cwd: Path | None = None, columns: str = WIDE, **kw: object
) -> subprocess.Popen[str]:
    """``tentacle ARGS`` started as a subprocess, its stdout and stderr piped as text
    (``kw``: more of Popen's arguments, or others for stdout and stderr)."""
    pipes: dict[str, object] = {"stdout": subprocess.PIPE, "stderr": subprocess.PIPE}
    return subprocess.Popen(  # type: ignore[call-overload,no-any-return]
        command(*args), cwd=cwd, env=env(columns), text=True, **(pipes | kw)
    )


def finished(proc: subprocess.Popen[str], timeout: float = 240) -> tuple[int, str, str]:
    """Waits for a ``tentacle`` subprocess: (exit status, stdout, stderr)."""
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err


def run_tentacle(
    *args: str, cwd: Path | None = None, timeout: float = 600, columns: str = WIDE, **kw: object
) -> subprocess.CompletedProcess[str]:
    """``tentacle ARGS`` as a subprocess, run to completion (``timeout`` seconds at most),
    its output captured as text (``kw``: more of ``subprocess.run``'s arguments)."""
    pipes: dict[str, object] = {"stdout": subprocess.PIPE, "stderr": subprocess.PIPE}
    return subprocess.run(  # type: ignore[call-overload,no-any-return]
        command(*args), cwd=cwd, env=env(columns), text=True, timeout=timeout, **(pipes | kw)
    )


def on_terminal(columns: int, *args: str, cwd: Path | None = None) -> tuple[int, str]:
    """``tentacle ARGS`` on a real pseudo-terminal ``columns`` wide: (exit status, what it
    showed, escape sequences removed). No COLUMNS: the width is the terminal's own."""
    env = {k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES")}
    env.update(PYTHONPATH=str(REPO), TERM="xterm", NO_COLOR="1")  # rich takes "dumb" as 80 wide
    leader, follower = pty.openpty()
    fcntl.ioctl(follower, termios.TIOCSWINSZ, struct.pack("HHHH", 50, columns, 0, 0))
    proc = subprocess.Popen(
        command(*args),
        cwd=cwd,
        env=env,
        stdin=follower,
        stdout=follower,
        stderr=follower,
    )
    os.close(follower)
    chunks = []
    while True:
        try:
            data = os.read(leader, 65536)
        except OSError:  # the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    code = proc.wait(timeout=120)
    os.close(leader)
    shown = b"".join(chunks).decode("utf-8", "replace")
    return code, re.sub(r"\x1b\[[0-9;?]*[a-zA-Z]", "", shown)
