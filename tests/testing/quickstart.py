"""docs/quickstart-real-rig.md taken apart into what a reader types, and the programs a test
of it talks to while they run: the served board (``tentacle sim serve``) and a command that
asks questions (``tentacle rig calibrate``).

The extraction is the one tests/test_docs_commands.py uses for ``tentacle`` lines (fenced
blocks, backslash continuations joined, comments cut), so the two agree on what the doc's
commands are.
"""

from __future__ import annotations

import json
import os
import queue
import re
import shlex
import signal
import subprocess
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tests.testing.cli import REPO, tentacle

DOC = REPO / "docs" / "quickstart-real-rig.md"
FENCE = re.compile(r"^```(?P<info>[^\n`]*)\n(?P<body>.*?)^```\s*$", re.M | re.S)
SHELL_BLOCKS = ("", "bash", "sh", "shell", "console")


@dataclass(frozen=True)
class Block:
    kind: str  # the fence's language, lower case ("" for none)
    line: int  # the block's first line in the file
    body: str

    @property
    def shell(self) -> bool:
        return self.kind in SHELL_BLOCKS

    def lines(self) -> list[tuple[int, list[str]]]:
        """(file line, words) of each line with something to run."""
        body = self.body.replace("\\\n", " ")
        found = []
        for offset, line in enumerate(body.splitlines()):
            words = shlex.split(line.lstrip("$ "), comments=True)
            if words:
                found.append((self.line + offset, words))
        return found


def blocks(doc: Path = DOC) -> list[Block]:
    text = doc.read_text(encoding="utf-8")
    return [
        Block(
            m.group("info").strip().split(" ")[0].lower(),
            text.count("\n", 0, m.start()) + 2,
            m.group("body"),
        )
        for m in FENCE.finditer(text)
    ]


def tentacle_lines(doc: Path = DOC) -> list[tuple[int, list[str]]]:
    """Every ``tentacle ...`` line of the doc's shell blocks: (file line, words after it)."""
    return [
        (line, words[1:])
        for block in blocks(doc)
        if block.shell
        for line, words in block.lines()
        if words[:1] == ["tentacle"]
    ]


class _Reader(threading.Thread):
    """A pipe read as it comes (prompts end without a newline), into one growing text."""

    def __init__(self, pipe: Any) -> None:
        super().__init__(daemon=True)
        self.fd = pipe.fileno()
        self.text = ""
        self.lines: queue.Queue[str] = queue.Queue()
        self._line = ""
        self.start()

    def run(self) -> None:
        while chunk := os.read(self.fd, 4096):
            piece = chunk.decode(errors="replace")
            self.text += piece
            self._line += piece
            while "\n" in self._line:
                line, self._line = self._line.split("\n", 1)
                self.lines.put(line)

    def wait_for(self, text: str, proc: subprocess.Popen[str], timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while text not in self.text:
            assert proc.poll() is None or text in self.text, (
                f"ended ({proc.returncode}) before {text!r}: {self.text[-2000:]}"
            )
            assert time.monotonic() < deadline, f"no {text!r} in {timeout} s: {self.text[-2000:]}"
            time.sleep(0.05)


class Asking:
    """A ``tentacle`` command whose questions are answered as they come (stdin a pipe)."""

    def __init__(self, words: list[str], cwd: Path) -> None:
        self.proc = tentacle(*words, cwd=cwd, stdin=subprocess.PIPE)
        assert self.proc.stdout is not None and self.proc.stderr is not None
        self.out, self.err = _Reader(self.proc.stdout), _Reader(self.proc.stderr)

    def answer(self, question: str, reply: str, timeout: float = 180) -> None:
        self.out.wait_for(question, self.proc, timeout)
        assert self.proc.stdin is not None
        self.proc.stdin.write(reply + "\n")
        self.proc.stdin.flush()

    def finish(self, timeout: float = 300) -> tuple[int, str, str]:
        assert self.proc.stdin is not None
        self.proc.stdin.close()
        code = self.proc.wait(timeout=timeout)
        self.out.join(10)
        self.err.join(10)
        return code, self.out.text, self.err.text


class ServedBoard:
    """``tentacle sim serve ... --json`` started as the doc has it, in the background."""

    def __init__(self, words: list[str], cwd: Path, timeout: float = 240) -> None:
        self.proc = tentacle(*words, "--json", cwd=cwd, stdin=subprocess.PIPE)
        assert self.proc.stdout is not None
        self.out = _Reader(self.proc.stdout)
        try:
            line = self.out.lines.get(timeout=timeout)
        except queue.Empty:
            self.proc.kill()
            raise AssertionError(f"the board was not served in {timeout} s") from None
        self.served: dict[str, Any] = json.loads(line)
        self.links = [Path(cwd, p) for p in self.served["links"]]

    def request(self, line: str, timeout: float = 30) -> str:
        assert self.proc.stdin is not None
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        return self.out.lines.get(timeout=timeout)

    def stop(self) -> tuple[int, float]:
        """SIGTERM: (its exit status, the seconds it took to end)."""
        t0 = time.monotonic()
        self.proc.send_signal(signal.SIGTERM)
        try:
            code = self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            raise
        return code, time.monotonic() - t0
