"""Numbers as people read them: a few significant digits, never ``4.050000000000001``.

Every human display (CLI tables and messages, plot annotations) formats through here, so a
float that is the sum of decimal fractions prints as the decimal it stands for.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

MISSING = "-"


def num(value: Any, digits: int = 4) -> str:
    """``value`` with ``digits`` significant digits (``-`` for None; ints and text as they are)."""
    if value is None:
        return MISSING
    if isinstance(value, bool) or not isinstance(value, float):
        return str(value)
    if not math.isfinite(value):
        return str(value)
    return f"{value:.{digits}g}"


def plain(value: Any, digits: int = 6) -> str:
    """A value of any JSON-like type for a ``key: value`` line: floats (also in lists) to
    ``digits`` significant digits, the rest as ``str``."""
    if isinstance(value, float):
        return num(value, digits)
    if isinstance(value, Sequence) and not isinstance(value, str):
        return "[" + ", ".join(plain(v, digits) for v in value) + "]"
    return str(value)
