"""Names a user gives hold no control characters: one check for every boundary.

A campaign name, a worker name (``--worker``), a rig port, a ``rigs.overrides`` key, a
database URL: each is stored and later echoed, to the terminal, the log file, the live
panel and the dashboard. An ESC sequence in one could clear the screen or recolour what
follows, a newline or a Unicode line separator could forge a log line, a NUL cuts the text
short in C code (and PostgreSQL refuses it). So they are refused where they come in, before
anything is written: C0 controls (NUL, ESC, newline, tab), DEL, the C1 controls
U+0080-U+009F, invisible format characters (bidi overrides, zero-width), the line and
paragraph separators U+2028/U+2029 and lone surrogates (bytes that were not UTF-8).
"""

from __future__ import annotations

import unicodedata
from typing import Annotated

from pydantic import AfterValidator

from orchestrator.errors import UserInputError

# Unicode categories: Cc control, Cf format, Cs surrogate, Zl line and Zp paragraph separator.
_REFUSED_CATEGORIES = frozenset({"Cc", "Cf", "Cs", "Zl", "Zp"})


def control_character(text: str) -> str | None:
    """Which control character ``text`` holds, and where, e.g. ``U+001B at character 4``."""
    for position, char in enumerate(text, 1):
        if unicodedata.category(char) in _REFUSED_CATEGORIES:
            return f"U+{ord(char):04X} at character {position}"
    return None


def _reason(text: str) -> str | None:
    found = control_character(text)
    if found is None:
        return None
    return f"holds the control character {found} (names may not hold control characters)"


def check_name(text: str, what: str) -> str:
    """``text`` unchanged, or a UserInputError naming ``what`` (e.g. ``--worker``)."""
    reason = _reason(text)
    if reason is not None:
        # repr() shows every control character escaped (\x1b, \n, \u2028), never raw.
        raise UserInputError(f"{what} {text!r}: {reason}")
    return text


def _plain(text: str) -> str:
    reason = _reason(text)
    if reason is not None:
        raise ValueError(reason)
    return text


# A campaign-file string refused (file:line: field path) when it holds a control character.
PlainName = Annotated[str, AfterValidator(_plain)]
