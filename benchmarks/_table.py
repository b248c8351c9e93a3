"""Shared helpers for benchmark tables: a rich table on stdout, and a timer."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

from rich.console import Console
from rich.measure import Measurement
from rich.table import Table


def print_table(title: str, columns: Sequence[str], rows: Sequence[Sequence[object]]) -> None:
    table = Table(title=title)
    for col in columns:
        table.add_column(col)
    for row in rows:
        table.add_row(*(f"{v:.4g}" if isinstance(v, float) else str(v) for v in row))
    console = Console()
    # A benchmark's numbers are the point: on a narrow terminal (or a CI log at COLUMNS=40)
    # print the table wider than the screen rather than cut a number to "0.0088…".
    natural = Measurement.get(console, console.options, table).maximum
    if natural > console.width:
        console = Console(width=natural)
    console.print(table)


def best_of(fn: Callable[[], object], repeat: int = 5) -> float:
    """Best wall time of ``repeat`` calls, in seconds (the least disturbed by other load)."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best
