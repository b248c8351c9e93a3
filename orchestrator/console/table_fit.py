"""Tables that fit the terminal: whole columns chosen by priority, never a cut number.

rich squeezes a table wider than the console by cutting cells to ``1.…``. Here every
column is as wide as its widest cell (its header wraps at spaces instead), columns are
taken in priority order while the table still fits, and the ones left out are named in the
caption (``--json`` has them all). When not even the essential columns fit, each row is
printed as a wrapped ``header value; ...`` paragraph instead of a table.
"""

from __future__ import annotations

import textwrap
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

# rich's default cell padding is one space each side; a boxed table draws one rule per
# column plus one.
_PADDING = 2


@dataclass(frozen=True)
class Column:
    """A table column: header, alignment and how essential it is (0 = always wanted)."""

    header: str
    priority: int = 0
    justify: str = "right"


def _header_lines(header: str, cells_width: int, wrap: bool) -> list[str]:
    if not wrap:
        return [header]
    words = header.split()
    width = max(cells_width, max((len(w) for w in words), default=0))
    return textwrap.wrap(header, width=width) or [""]


def column_width(column: Column, cells: Sequence[str], wrap: bool = True) -> int:
    """Characters the column needs: its widest cell, or its header (its longest line once
    wrapped at spaces, with ``wrap``)."""
    cells_width = max((len(c) for c in cells), default=0)
    lines = _header_lines(column.header, cells_width, wrap)
    return max(cells_width, *(len(line) for line in lines))


def chosen_columns(
    columns: Sequence[Column], rows: Sequence[Sequence[str]], width: int, wrap: bool = True
) -> list[int]:
    """Indices (in table order) of the columns that fit ``width``, essential ones first."""
    need = [column_width(c, [r[i] for r in rows], wrap) + _PADDING for i, c in enumerate(columns)]
    chosen: list[int] = []
    total = 1  # the left border
    for i in sorted(range(len(columns)), key=lambda i: (columns[i].priority, i)):
        if total + need[i] + 1 <= width:
            chosen.append(i)
            total += need[i] + 1
    return sorted(chosen)


def print_table(
    console: Any,
    title: str,
    columns: Sequence[Column],
    rows: Sequence[Sequence[str]],
    *,
    min_columns: int = 4,
    styles: Sequence[str | None] | None = None,
) -> list[str]:
    """Print ``rows`` under ``title`` at the console's width; the headers left out.
    ``styles``: a rich style per row (``"strike"`` for an excluded trial), or None."""
    from rich.table import Table

    width = int(console.width)
    wrap = len(chosen_columns(columns, rows, width, wrap=False)) < len(columns)
    keep = chosen_columns(columns, rows, width, wrap)
    essential = [i for i, c in enumerate(columns) if c.priority == 0]
    if len(keep) < min(min_columns, len(columns)) or not set(essential) <= set(keep):
        _print_records(console, title, columns, rows, styles)
        return []
    left_out = [columns[i].header for i in range(len(columns)) if i not in keep]
    caption = None
    if left_out:
        caption = f"left out to fit {width} columns: {', '.join(left_out)} (see --json)"
    table = Table(title=title, caption=caption)
    for i in keep:
        c = columns[i]
        cells = [r[i] for r in rows]
        cw = column_width(c, cells, wrap)
        lines = _header_lines(c.header, max((len(x) for x in cells), default=0), wrap)
        table.add_column(
            "\n".join(lines),
            justify=c.justify,  # type: ignore[arg-type]
            no_wrap=True,
            min_width=cw,
            max_width=cw,
        )
    for k, r in enumerate(rows):
        table.add_row(*(r[i] for i in keep), style=styles[k] if styles else None)
    console.print(table)
    return left_out


def _print_records(
    console: Any,
    title: str,
    columns: Sequence[Column],
    rows: Sequence[Sequence[str]],
    styles: Sequence[str | None] | None = None,
) -> None:
    """Too narrow for a table: one wrapped paragraph per row (numbers whole)."""
    from rich.text import Text

    console.print(Text(title, style="bold"))
    for k, r in enumerate(rows):
        text = "; ".join(f"{c.header} {v}" for c, v in zip(columns, r, strict=True))
        console.print(Text(text, style=(styles[k] if styles else None) or ""))
