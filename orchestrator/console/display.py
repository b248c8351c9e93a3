"""The live view of a running campaign: a rich panel on a terminal, plain lines otherwise.

The runner owns a :class:`Progress` (plain data) and tells the display when something
happened; the display only renders. On a TTY it is a ``rich.live.Live`` panel (trial k of N,
elapsed and ETA, current setting, last scores, best so far, rig status and fault counts);
when stderr is not a terminal (CI, ``nohup``, a pipe) every event is one plain line, so logs
stay greppable. Everything goes to stderr: stdout stays free for ``--json`` documents.

The panel is drawn from the :class:`Progress` each time rich refreshes it (4 times a second),
not from a copy made at the last event, so the clock and the bar of the trial in flight move
between events and a line printed above the panel never sits over stale rows. A signal
handler may not print (the main thread may be halfway through a write): it calls
:meth:`CampaignDisplay.notice`, which only queues, and the display's own thread prints it
within a quarter of a second.
"""

from __future__ import annotations

import datetime as dt
import math
import queue
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from types import TracebackType
from typing import Any, TextIO

from rich.console import Console, Group
from rich.live import Live
from rich.progress_bar import ProgressBar
from rich.table import Table
from rich.text import Text

from orchestrator.metric_registry import OBJECTIVE_METRICS, metric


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
    rig_status: str = "not connected yet"
    faults: dict[str, int] = field(default_factory=dict)
    consecutive_failures: int = 0
    total_failures: int = 0
    note: str = ""
    trial_started: float | None = None  # time.monotonic() when the trial in flight began
    trial_seconds: float | None = None  # its planned tank time
    # The wall clock the ETA is read on (the computer's local time; a test fixes it).
    clock: Callable[[], dt.datetime] = field(default=lambda: dt.datetime.now().astimezone())

    @property
    def elapsed_s(self) -> float:
        return time.monotonic() - self.run_started

    def start_trial(self, planned_seconds: float) -> None:
        self.trial_started = time.monotonic()
        self.trial_seconds = planned_seconds

    def end_trial(self) -> None:
        self.trial_started = self.trial_seconds = None

    @property
    def trial_elapsed_s(self) -> float | None:
        return None if self.trial_started is None else time.monotonic() - self.trial_started

    @property
    def eta_s(self) -> float | None:
        """Remaining trials times this run's mean wall time per trial; before the first trial
        of this run has ended, the trial in flight's planned time stands in for the mean."""
        if self.total_trials is None:
            return None
        remaining = max(self.total_trials - self.finished, 0)
        if self.finished_this_run:
            return remaining * self.elapsed_s / self.finished_this_run
        in_trial = self.trial_elapsed_s
        if in_trial is None or not self.trial_seconds:
            return None
        left_in_trial = max(self.trial_seconds - in_trial, 0.0)
        return left_in_trial + max(remaining - 1, 0) * self.trial_seconds


def _clock(seconds: float | None) -> str:
    if seconds is None:
        return "--:--"
    s = round(seconds)
    h, rem = divmod(s, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m:02d}:{s:02d}"


def _duration(seconds: float) -> str:
    if seconds < 60:
        return f"{round(seconds)} s"
    hours, minutes = divmod(round(seconds / 60), 60)
    return f"{hours} h {minutes} min" if hours else f"{minutes} min"


def eta_text(seconds: float | None, now: dt.datetime) -> str:
    """When the campaign should end, as a clock time and a countdown: ``02:41 (in 3 h 12 min)``
    (the weekday first when it is a day or more away, the date when a week or more)."""
    if seconds is None:
        return "--:--"
    # Whole minutes beyond the first, so the clock time and the countdown agree.
    ahead = (
        dt.timedelta(seconds=seconds) if seconds < 60 else dt.timedelta(minutes=round(seconds / 60))
    )
    at = now + ahead
    # Within a day the countdown tells tonight from tomorrow; further out, the day is named.
    days = ahead / dt.timedelta(days=1)
    when = f"{at:%H:%M}" if days < 1 else f"{at:%a %H:%M}" if days < 7 else f"{at:%Y-%m-%d %H:%M}"
    return f"{when} (in {_duration(seconds)})"


def _scores(scores: dict[str, float]) -> str:
    """Scores already in display units, each with its unit (``tip_deflection=32.8 deg``)."""
    return "  ".join(metric(k).display_text(v) for k, v in scores.items()) or "-"


class CampaignDisplay:
    """Context manager; ``live=None`` chooses the panel only when ``stream`` is a terminal."""

    def __init__(self, stream: TextIO | None = None, live: bool | None = None) -> None:
        self._stream = stream if stream is not None else sys.stderr
        self._console = Console(
            file=self._stream,
            highlight=False,
            markup=False,
            emoji=False,
            force_terminal=True if live else None,  # live=True: the panel, whatever the stream
        )
        self.live = self._console.is_terminal if live is None else live
        self._live: Live | None = None
        self._progress: Progress | None = None
        self._notices: queue.SimpleQueue[str | None] = queue.SimpleQueue()  # reentrant put
        self._printer: threading.Thread | None = None
        self._write_lock = threading.Lock()

    def __enter__(self) -> CampaignDisplay:
        if self.live:
            self._live = Live(
                console=self._console,
                refresh_per_second=4,
                transient=False,
                get_renderable=self._panel,
            )
            self._live.__enter__()
        self._printer = threading.Thread(
            target=self._print_notices, name="display-notices", daemon=True
        )
        self._printer.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._printer is not None:
            self._notices.put(None)  # wakes the printer, which prints what is queued, then ends
            self._printer.join(timeout=2.0)
            self._printer = None
        if self._live is not None:
            self._live.refresh()
            self._live.__exit__(exc_type, exc, tb)
            self._live = None

    def event(self, message: str, progress: Progress) -> None:
        """Something happened: a line (plain mode, or above the live panel, which is redrawn
        from ``progress`` as it is now)."""
        self._progress = progress
        self._write(message)

    def notice(self, message: str) -> None:
        """Show ``message`` soon; safe from a signal handler (it only queues)."""
        self._notices.put(message)

    # What the stop notice says comes next: the single-rig runner's words; a worker's are
    # set by orchestrator/campaign/worker.py (a worker is not resumed, it joins again).
    after_stop: tuple[str, str] = (
        "then the campaign stops (resume it with `tentacle resume`)",
        "it is re-run on resume",
    )

    def stop_requested(self, signal_name: str) -> None:
        """The first Ctrl-C or SIGTERM (called from the signal handler): say at once what
        happens now, and what a second Ctrl-C would do, before anyone presses it again."""
        then, rerun = self.after_stop
        if signal_name == "SIGINT":
            message = (
                f"Ctrl-C: the trial in progress will finish and be stored, {then}. "
                "Ctrl-C again aborts the trial now: the servo is parked and the trial marked "
                f"interrupted ({rerun})."
            )
        else:
            message = f"{signal_name}: the trial in progress will finish and be stored, {then}."
        if self._progress is not None:
            self._progress.note = "stopping after this trial"
        self.notice(message)

    def _print_notices(self) -> None:
        while True:
            message = self._notices.get()
            if message is None:
                return
            self._write(message)

    def _write(self, message: str) -> None:
        with self._write_lock:  # the main thread's events and the printer's notices
            if self._live is not None:
                # rich redraws the panel it drew last under a printed line: bring it up to
                # date first, so the line never sits over stale rows.
                self._live.refresh()
                self._live.console.print(Text(message), soft_wrap=True)
            elif self._progress is not None:
                print(self.line(message, self._progress), file=self._stream, flush=True)
            else:
                print(message, file=self._stream, flush=True)

    def _panel(self) -> Group:
        return Group() if self._progress is None else self.render(self._progress)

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
            else f"{metric(p.objective).display_text(p.best_value)} at #{p.best_index}  "
            f"{p.best_setting}"
        )
        faults = "  ".join(f"{k}={v}" for k, v in sorted(p.faults.items()) if v) or "none"
        rows: list[tuple[str, str]] = [
            ("campaign", f"{p.campaign}  (objective {p.objective})"),
            ("trial", f"{p.finished} of {total}  ({p.completed} completed)"),
            ("elapsed", _clock(p.elapsed_s)),
            ("ETA", eta_text(p.eta_s, p.clock())),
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
        in_trial = p.trial_elapsed_s
        if in_trial is not None and p.trial_seconds:
            done = min(in_trial, p.trial_seconds)
            line = Table.grid(padding=(0, 1))
            line.add_row(
                ProgressBar(total=p.trial_seconds, completed=done, width=30),
                Text(f"{in_trial:.0f} s of {p.trial_seconds:.0f} s (tank time)"),
            )
            table.add_row("this trial", line)
        return Group(table)


# ---------------------------------------------------------------------------- text


def setting_text(frequency_hz: float, amplitude_deg: float, f0_hz: float | None = None) -> str:
    """A setting as the user reads it: ``1.280 Hz (f/f0 0.400), 20.00 deg``."""
    ratio = f" (f/f0 {frequency_hz / f0_hz:.3f})" if f0_hz else ""
    return f"{frequency_hz:.3f} Hz{ratio}, {amplitude_deg:.2f} deg"


def objective_text(name: str, value: float | None) -> str:
    """The objective as the user reads it: degrees for the tip, newtons for thrust."""
    if value is None:
        return f"{name}=-"
    m = metric(name)
    unit = f" {m.display_unit}" if m.display_unit else ""
    return f"{m.name}={m.to_display(value):.4g}{unit}"


def score_summary(scores: Any) -> dict[str, float]:
    """The last scores for the display, in the user's units (degrees at the edge)."""
    out = {}
    for m in OBJECTIVE_METRICS:
        v = getattr(scores, m.score_attribute, None)
        if isinstance(v, int | float) and math.isfinite(v):
            out[m.name] = float(v) * m.display_scale
    return out
