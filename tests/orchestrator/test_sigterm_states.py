"""SIGTERM ends a real `tentacle run` within a bound in every state it can be waiting in: on
an alert target's socket, on a database another connection holds locked, on a rig that
sends nothing. Each case brings the process into its state, sends SIGTERM and checks the
exit status (143, or the signal's own death once the campaign is over), the servo (the
device's own report in the log) and what became of the trial."""

from __future__ import annotations

import signal
import sqlite3
import subprocess
import time
from pathlib import Path

import pytest

from tests.testing.alert_targets import Trickler, stuck_alerts
from tests.testing.campaign import rows, wait_for, write_campaign
from tests.testing.cli import tentacle

EXIT_BOUND_S = 15.0  # the documented bound is 10 s (docs/campaigns.md); slack for load
PARKED = "servo parked: device reports"


def ended_within(proc: subprocess.Popen[str], bound_s: float) -> tuple[int, str]:
    try:
        _, err = proc.communicate(timeout=bound_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise AssertionError(f"still running {bound_s} s after SIGTERM") from None
    return proc.returncode, err


def sigterm_with_the_database_locked(tmp_path: Path, *run_args: str) -> Path:
    """``tentacle run FILE RUN_ARGS`` stopped by SIGTERM while the test holds SQLite's write
    lock; checks it stopped within the bound, as stopped, the servo parked. The file."""
    # realtime=1: the trial lasts seconds, so the lock is taken while it plays and the
    # runner then waits on it to store the trial.
    path = write_campaign(tmp_path, query="&realtime=1", trials=1, cycles=2)
    proc = tentacle("run", str(path), *run_args, cwd=tmp_path)
    db = tmp_path / "r.db"
    wait_for(lambda: len(rows(db, "status = 'running'")) == 1, proc)
    holder = sqlite3.connect(db, isolation_level=None)
    try:
        holder.execute("BEGIN IMMEDIATE")  # SQLite's write lock, held by the test
        time.sleep(4.0)  # the trial ends meanwhile: its commit waits on the lock
        proc.send_signal(signal.SIGTERM)
        rc, err = ended_within(proc, EXIT_BOUND_S)
    finally:
        holder.rollback()
        holder.close()
    assert rc == 128 + signal.SIGTERM, err[-3000:]
    assert "Traceback" not in err
    log = (tmp_path / "r.log").read_text()
    assert "stopped by SIGTERM while the database was locked" in log
    assert PARKED in log
    return path


def test_sigterm_while_another_connection_holds_the_database_locked(tmp_path: Path) -> None:
    path = sigterm_with_the_database_locked(tmp_path, "--lease-grace", "1")
    db = tmp_path / "r.db"
    # The attempt could not be stored: the next start settles it interrupted and re-runs it.
    again = tentacle("run", str(path), "--resume", cwd=tmp_path)
    rc, err = ended_within(again, 120)
    assert rc == 0, err[-3000:]
    assert [(r["idx"], r["attempt"], r["status"]) for r in rows(db)] == [
        (0, 1, "interrupted"),
        (0, 2, "completed"),
    ]


def test_a_worker_sigterm_while_another_connection_holds_the_database_locked(
    tmp_path: Path,
) -> None:
    # The same state for a multi-rig worker (tentacle run --worker): the write gives up at
    # once and the worker stops as stopped (143), not as failed or as bad input.
    sigterm_with_the_database_locked(tmp_path, "--worker", "w1")


@pytest.mark.parametrize(
    "query,status,servo",
    [
        # Silent from the wave's start for 2.5 s (past stall_abort_s, 2 s): a stall after
        # the first samples arrived is the trial's failure (docs/campaigns.md).
        ("&stall_after=0&stall_for=2.5", "failed", PARKED),
        # The port goes away for good: the runner waits out reconnect_budget_s (5 s); a
        # lost rig is not the setting's fault, the attempt is interrupted. Nothing reaches
        # the servo (the device's watchdog parks it): the log says parking failed.
        ("&disconnect_after=0", "interrupted", "parking the servo failed"),
    ],
)
def test_sigterm_while_the_rig_sends_nothing(
    tmp_path: Path, query: str, status: str, servo: str
) -> None:
    path = write_campaign(tmp_path, query=query, trials=3)
    proc = tentacle("run", str(path), cwd=tmp_path)
    db = tmp_path / "r.db"
    wait_for(lambda: len(rows(db, "status = 'running'")) == 1, proc)
    proc.send_signal(signal.SIGTERM)
    # The trial ends within the rig's own time-outs (twice reconnect_budget_s for a port
    # that is gone: the trial's, then the park's), then the campaign stops.
    rc, err = ended_within(proc, EXIT_BOUND_S + 10.0)
    assert rc == 128 + signal.SIGTERM, err[-3000:]
    assert "Traceback" not in err
    # The trial is settled (never left running), and no further one was started.
    assert [(r["idx"], r["status"]) for r in rows(db)] == [(0, status)]
    log = (tmp_path / "r.log").read_text()
    assert servo in log


@pytest.mark.parametrize("kind", ["webhook", "email"])
def test_sigterm_while_an_alert_target_trickles(tmp_path: Path, kind: str) -> None:
    trickler = Trickler()
    try:
        extra = stuck_alerts(kind, trickler.port, 120)
        path = write_campaign(tmp_path, trials=1)
        path.write_text(path.read_text() + extra)
        proc = tentacle("run", str(path), cwd=tmp_path)
        log = tmp_path / "r.log"
        wait_for(lambda: trickler.connections >= 1, proc)
        proc.send_signal(signal.SIGTERM)
        rc, err = ended_within(proc, EXIT_BOUND_S)
    finally:
        trickler.close()
    # The campaign was over (stored, parked, lease released): the signal ends the process
    # itself, which the shell reports as 143 too.
    assert rc in (-signal.SIGTERM, 128 + signal.SIGTERM), err[-3000:]
    text = log.read_text()
    assert "campaign completed" in text and PARKED in text
    assert [r["status"] for r in rows(tmp_path / "r.db")] == ["completed"]
