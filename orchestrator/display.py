"""The live view of a running campaign: a rich panel on a terminal, plain lines otherwise.

The runner owns a :class:`Progress` (plain data) and tells the display when something
happened; the display only renders. On a TTY it is a ``rich.live.Live`` panel (trial k of N,
elapsed and ETA, current setting, last scores, best so far, rig status and fault counts);
when stderr is not a terminal (CI, ``nohup``, a pipe) every event is one plain line, so logs
stay greppable. Everything goes to stderr: stdout stays free for ``--json`` documents.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from types import TracebackType
from typing import TextIO

from rich.console import Console, Group
from rich.live import Live
from rich.table import Table
from rich.text import Text


@dataclass
class Progress:
    """What the display shows; the runner fills it in."""

    campaign: str
    objective: str
    total_trials: int | None
    finished: int = 0  # trials in a terminal state, this campaign (earlier runs included)
    completed: int = 0
    run_started: float = field(default_factory=time.monotonic)
    finished_this_run: int = 0  # attempts run by this process (the ETA's time base)
    current_index: int | None = None
    current_setting: str = ""
    last_scores: dict[str, float] = field(default_factory=dict)
    last_status: str = ""
    best_index: int | None = None
    best_value: float | None = None
    best_setting: str = ""
    rig_status: str = "not connected"
    faults: dict[str, int] = field(default_factory=dict)
    consecutive_failures: int = 0
    total_failures: int = 0
    note: str = ""

    @property
    def elapsed_s(self) -> float:
        return time.monotonic() - self.run_started

    @property
    def eta_s(self) -> float | None:
        """Remaining trials times this run's mean wall time per trial (None until known)."""
        if self.total_trials is None or self.finished_this_run == 0:
            return None
        remaining = max(self.total_trials - self.finished, 0)
        return remaining * self.elapsed_s / self.finished_this_run


def _clock(seconds: float | None) -> str:
    if seconds is None:
        return "--:--"
    s = round(seconds)
    h, rem = divmod(s, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m:02d}:{s:02d}"


def _scores(scores: dict[str, float]) -> str:
    return "  ".join(f"{k}={v:.4g}" for k, v in scores.items()) or "-"


class CampaignDisplay:
    """Context manager; ``live=None`` chooses the panel only when ``stream`` is a terminal."""

    def __init__(self, stream: TextIO | None = None, live: bool | None = None) -> None:
        self._stream = stream if stream is not None else sys.stderr
        self._console = Console(file=self._stream, highlight=False)
        self.live = self._console.is_terminal if live is None else live
        self._live: Live | None = None
        self._progress: Progress | None = None

    def __enter__(self) -> CampaignDisplay:
        if self.live:
            self._live = Live(
                Text(""), console=self._console, refresh_per_second=4, transient=False
            )
            self._live.__enter__()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._live is not None:
            if self._progress is not None:
                self._live.update(self.render(self._progress))
            self._live.__exit__(exc_type, exc, tb)
            self._live = None

    def event(self, message: str, progress: Progress) -> None:
        """Something happened: a line (plain mode, or above the live panel) and a repaint."""
        self._progress = progress
        if self._live is not None:
            self._live.console.print(Text(message))
            self._live.update(self.render(progress))
        else:
            print(self.line(message, progress), file=self._stream, flush=True)

    def line(self, message: str, p: Progress) -> str:
        total = "?" if p.total_trials is None else str(p.total_trials)
        return f"[{p.campaign} {p.finished}/{total} {_clock(p.elapsed_s)}] {message}"

    def render(self, p: Progress) -> Group:
        total = "?" if p.total_trials is None else str(p.total_trials)
        table = Table.grid(padding=(0, 2))
        table.add_column(style="bold")
        table.add_column()
        current = "-" if p.current_index is None else f"#{p.current_index}  {p.current_setting}"
        best = (
            "-"
            if p.best_index is None or p.best_value is None
            else f"{p.objective}={p.best_value:.4g} at #{p.best_index}  {p.best_setting}"
        )
        faults = "  ".join(f"{k}={v}" for k, v in sorted(p.faults.items()) if v) or "none"
        rows = [
            ("campaign", f"{p.campaign}  (objective {p.objective})"),
            ("trial", f"{p.finished} of {total}  ({p.completed} completed)"),
            ("elapsed / ETA", f"{_clock(p.elapsed_s)} / {_clock(p.eta_s)}"),
            ("current", current),
            ("last", f"{p.last_status} {_scores(p.last_scores)}".strip()),
            ("best so far", best),
            ("rig", p.rig_status),
            ("faults", faults),
            ("failures", f"{p.consecutive_failures} in a row, {p.total_failures} in all"),
        ]
        if p.note:
            rows.append(("note", p.note))
        for key, value in rows:
            table.add_row(key, Text(value))
        return Group(table)
