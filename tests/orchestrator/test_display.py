"""The live view: it moves between events, shows the trial in flight, and says what Ctrl-C does.

The panel is drawn on a real pseudo-terminal (what a person's terminal is to the program),
read back from its other end; the truths are the values the test put into the Progress and
the wall clock.
"""

from __future__ import annotations

import datetime as dt
import fcntl
import io
import os
import pty
import re
import struct
import termios
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TextIO

import pytest
from rich.console import Console

from orchestrator.console.display import CampaignDisplay, Progress, eta_text

ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")  # colours and cursor moves
ELAPSED = re.compile(r"elapsed\s+(\d\d:\d\d)\b")
ETA = re.compile(r"ETA\s+(--:--|\d\d:\d\d \(in \d+ (?:s|min)\))")


class Screen:
    """What the terminal received so far, colours and cursor moves removed."""

    def __init__(self) -> None:
        self.raw = bytearray()

    @property
    def text(self) -> str:
        return ANSI.sub("", self.raw.decode("utf-8", "replace"))


@contextmanager
def terminal(columns: int = 100, rows: int = 40) -> Iterator[tuple[TextIO, Screen]]:
    """A pseudo-terminal: the display writes to its slave end, the test reads the master."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", rows, columns, 0, 0))
    screen = Screen()

    def read() -> None:
        while True:
            try:
                chunk = os.read(master, 65536)
            except OSError:  # the slave end closed
                return
            if not chunk:
                return
            screen.raw += chunk

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    stream = open(slave, "w", encoding="utf-8", closefd=True)  # noqa: SIM115 - closed below
    try:
        yield stream, screen
    finally:
        stream.close()
        reader.join(timeout=5)
        os.close(master)


def interactive_terminal(monkeypatch: pytest.MonkeyPatch) -> None:
    """As a user's: an interactive TERM, and the size the terminal reports (COLUMNS and
    LINES, which rich would prefer, left to the pty's window size)."""
    monkeypatch.setenv("TERM", "xterm-256color")
    monkeypatch.delenv("COLUMNS", raising=False)
    monkeypatch.delenv("LINES", raising=False)


def test_eta_before_any_trial_of_this_run_ended_comes_from_the_trial_in_flight() -> None:
    p = Progress(campaign="c", objective="twi", total_trials=5)
    assert p.eta_s is None  # nothing to go by yet
    p.start_trial(30.0)
    assert p.trial_started is not None
    p.trial_started -= 12.0  # 12 s into a 30 s trial
    # 18 s left of this trial, then 4 more trials of the same planned length.
    assert p.eta_s == pytest.approx(18.0 + 4 * 30.0, abs=0.5)
    p.end_trial()
    p.finished, p.finished_this_run = 1, 1
    p.run_started = time.monotonic() - 40.0  # one trial took 40 s of wall time
    assert p.eta_s == pytest.approx(4 * 40.0, abs=0.5)


def test_the_eta_is_a_clock_time_with_a_countdown() -> None:
    now = dt.datetime(2026, 12, 23, 23, 29, 10)
    assert eta_text(3 * 3600 + 12 * 60, now) == "02:41 (in 3 h 12 min)"  # past midnight
    assert eta_text(40 * 60 + 20, now) == "00:09 (in 40 min)"
    assert eta_text(45.0, now) == "23:29 (in 45 s)"
    assert eta_text(None, now) == "--:--"
    later = dt.datetime(2026, 12, 23, 14, 35)  # a Wednesday
    assert eta_text(12 * 60, later) == "14:47 (in 12 min)"
    assert eta_text(30 * 3600, later) == "Thu 20:35 (in 30 h 0 min)"
    assert eta_text(8 * 24 * 3600, later) == "2026-12-31 14:35 (in 192 h 0 min)"


def test_the_panel_shows_the_eta_on_its_clock() -> None:
    """Three trials planned at 10 min each, the first just begun: done at 10:00 + 30 min."""
    p = Progress(campaign="c", objective="twi", total_trials=3)
    p.clock = lambda: dt.datetime(2026, 12, 23, 10, 0, 0)
    p.start_trial(600.0)
    out = io.StringIO()
    Console(file=out, width=100, color_system=None).print(CampaignDisplay(stream=out).render(p))
    assert re.search(r"ETA\s+10:30 \(in 30 min\)", out.getvalue()), out.getvalue()


def test_the_live_panel_ticks_between_events_with_a_bar_for_the_trial(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    interactive_terminal(monkeypatch)
    p = Progress(campaign="c", objective="twi", total_trials=3)
    p.start_trial(10.0)
    with terminal() as (stream, screen), CampaignDisplay(stream=stream) as display:
        assert display.live  # a terminal: the panel
        display.event("trial 0 (attempt 1) started", p)
        time.sleep(2.6)  # no event in this time: only the panel's own refresh draws
    out = screen.text
    readings = {m.group(1) for m in ELAPSED.finditer(out)}
    assert {"00:00", "00:01", "00:02"} <= readings, readings
    etas = {m.group(1) for m in ETA.finditer(out)}
    assert etas, out
    assert "--:--" not in etas  # known from the trial in flight: 10 s + 2 more of 10 s
    assert "━" in out and "of 10 s (tank time)" in out  # the trial's progress bar


def test_a_line_printed_above_the_panel_is_followed_by_current_rows(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    interactive_terminal(monkeypatch)
    p = Progress(campaign="c", objective="twi", total_trials=3)
    with terminal() as (stream, screen):
        with CampaignDisplay(stream=stream) as display:
            display.event("estimator loaded", p)
            time.sleep(0.3)  # the panel is drawn (rig: not connected yet), then the rig opens
            p.rig_status = "sim://dragonskin: tentacle-sim-fw 1.0"
            display.event("rig connected: sim://dragonskin: tentacle-sim-fw 1.0", p)
            time.sleep(0.5)  # the panel's next refreshes
        after = screen.text.split("rig connected: sim://dragonskin")[1]
    assert "not connected" not in after
    assert re.search(r"rig\s+sim://dragonskin: tentacle-sim-fw 1\.0", after)


def test_a_first_ctrl_c_is_said_on_screen_at_once() -> None:
    stream = io.StringIO()  # not a terminal: plain lines
    p = Progress(campaign="c", objective="twi", total_trials=3)
    with CampaignDisplay(stream=stream) as display:
        assert not display.live
        display.event("trial 0 (attempt 1) started", p)
        display.stop_requested("SIGINT")  # what the signal handler calls; no event follows
        t_end = time.monotonic() + 5.0
        while "Ctrl-C again" not in stream.getvalue() and time.monotonic() < t_end:
            time.sleep(0.02)
        shown = stream.getvalue()  # before the display closes (which would flush it anyway)
    text = " ".join(shown.split())
    assert "the trial in progress will finish and be stored" in text
    assert "Ctrl-C again aborts the trial now: the servo is parked" in text
