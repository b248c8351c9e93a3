"""The CLI's consoles: messages are never hard-wrapped and user text is never read as markup.

rich, writing to something that is not a terminal (a pipe, a log, pytest's capture), wraps
every line at ``COLUMNS`` or 80 columns by inserting newlines; a long path then moves the
break into the middle of a message, a path or a hash. ``soft_wrap=True`` leaves wrapping to
whoever shows the text (a terminal wraps on its own; a log keeps one line per message).

Every string the user supplied (a file name, a campaign name, a ``--db`` value, an exception
text quoting them) may hold brackets or colons: ``markup=False`` and ``emoji=False`` make
rich print ``[red]x[/red]`` and ``:smile:`` as they are. Styled words come from :func:`styled`
(a ``Text``), never from markup in an f-string.
"""

from __future__ import annotations

from rich.console import Console
from rich.text import Text


def stderr_console() -> Console:
    """Messages for the person at the terminal: one unwrapped line each, literal text."""
    return Console(stderr=True, highlight=False, markup=False, emoji=False, soft_wrap=True)


def table_console() -> Console:
    """Tables on stdout: the terminal's width, or 200 columns when piped (not squeezed)."""
    console = Console(highlight=False, markup=False, emoji=False)
    if not console.is_terminal:
        console = Console(width=200, highlight=False, markup=False, emoji=False)
    return console


def styled(label: str, style: str, rest: str = "") -> Text:
    """``label`` in ``style`` followed by ``rest`` as literal text (no markup parsed)."""
    return Text.assemble((label, style), rest)


def say(message: str) -> None:
    """One literal, unwrapped line on stderr."""
    stderr_console().print(message)


def warning(message: str) -> None:
    """``warning: message`` on stderr: something left out, the command carries on."""
    say(f"warning: {message}")
