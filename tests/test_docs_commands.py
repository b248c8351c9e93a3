"""Every ``tentacle ...`` command in README.md and docs/*.md names a command and options the
CLI has (issue 25: docs' commands must run as written).

A reader copies these lines. Running each one needs its campaign, database or rig, so this
checks what can go stale without them: the command path (``results rigs``) and every
``--option``. The truth is the CLI's own command tree, the one ``tentacle`` parses with
(typer's, which carries its own copy of click: hence no isinstance checks on click types).
"""

from __future__ import annotations

import re
import shlex
from pathlib import Path
from typing import Any

import pytest
import typer

ROOT = Path(__file__).resolve().parent.parent
DOCUMENTS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
FENCE = re.compile(r"^```(?P<info>[^\n`]*)\n(?P<body>.*?)^```\s*$", re.M | re.S)
SHELL_BLOCKS = ("", "bash", "sh", "shell", "console")


def doc_commands() -> list[tuple[str, list[str]]]:
    """(``file:line``, words after ``tentacle``) of every command line in a shell block;
    backslash continuations joined, comments cut."""
    found = []
    for doc in DOCUMENTS:
        text = doc.read_text(encoding="utf-8")
        for m in FENCE.finditer(text):
            if m.group("info").strip().split(" ")[0].lower() not in SHELL_BLOCKS:
                continue
            first = text.count("\n", 0, m.start()) + 2
            body = m.group("body").replace("\\\n", " ")
            for offset, line in enumerate(body.splitlines()):
                words = shlex.split(line.lstrip("$ "), comments=True)
                if words[:1] == ["tentacle"]:
                    found.append((f"{doc.relative_to(ROOT)}:{first + offset}", words[1:]))
    return found


COMMANDS = doc_commands()


def _command(words: list[str]) -> tuple[Any, list[str], str]:
    """The command the words name, the words left for it, and its path."""
    from orchestrator.cli import app

    command = typer.main.get_command(app)
    path = []
    while words and words[0] in getattr(command, "commands", {}):
        path.append(words[0])
        command = command.commands[words.pop(0)]
    return command, words, " ".join(path)


def test_the_docs_hold_commands_to_check() -> None:
    assert len(COMMANDS) >= 30


@pytest.mark.parametrize(("where", "words"), COMMANDS, ids=[w for w, _ in COMMANDS])
def test_a_documented_command_parses(where: str, words: list[str]) -> None:
    command, rest, path = _command(list(words))
    assert not getattr(command, "commands", None), f"{where}: no command {' '.join(words[:2])!r}"
    options = {o for p in command.params for o in (*p.opts, *p.secondary_opts)}
    for word in rest:
        name = word.split("=", 1)[0]
        if name.startswith("--"):
            assert name in options | {"--help"}, f"{where}: {path} has no option {name}"
