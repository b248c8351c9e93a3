"""A bad flag, a missing argument or a bad option value is printed as every other error
is: one ``error:`` line naming the command and what is wrong, at most a hint line, exit 2.

Driven as a user drives it: the real program as a subprocess on a 40-column "terminal"
(COLUMNS=40, where rich would draw its box and wrap it), its exit status and stderr.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.testing.cli import run_tentacle

# rich's panels are drawn with the Unicode box-drawing block.
BOX_DRAWING = {chr(c) for c in range(0x2500, 0x2580)}


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (["serve", "--bogus"], ["tentacle serve", "--bogus"]),
        (["run"], ["tentacle run", "FILE"]),
        (["run", "x.yaml", "--no-such-flag"], ["tentacle run", "--no-such-flag"]),
        (["check"], ["tentacle check", "FILE"]),
        (["results", "show"], ["tentacle results show", "NAME"]),
        (["results", "list", "--db"], ["--db", "requires an argument"]),
        (["serve", "--port", "99999"], ["tentacle serve", "--port"]),
        (["twin", "--nope"], ["tentacle twin", "--nope"]),
        (["no-such-command"], ["no-such-command"]),
    ],
)
def test_a_usage_error_is_one_error_line(tmp_path: Path, argv: list[str], says: list[str]) -> None:
    done = run_tentacle(*argv, cwd=tmp_path, timeout=120, columns="40")
    assert done.returncode == 2, done.stderr
    assert not BOX_DRAWING & set(done.stderr), done.stderr
    lines = done.stderr.strip().splitlines()
    assert 1 <= len(lines) <= 2, done.stderr
    assert lines[0].startswith("error: "), done.stderr
    assert all(word in lines[0] for word in says), done.stderr
    if len(lines) == 2:
        assert lines[1].startswith("Try 'tentacle") and lines[1].endswith("-h' for help.")
    assert done.stdout == ""
    assert list(tmp_path.iterdir()) == []  # nothing written
