"""One campaign, one process: the lease, tried with real concurrent processes.

Independent truths: the processes are real ``tentacle`` subprocesses started at the same
moment, stopped with SIGSTOP and killed with SIGKILL; what they left is read with Python's
own ``sqlite3``; the serial port's lock is taken by another process on a real pty.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import tty
from collections import Counter
from pathlib import Path

import pytest

from tests.testing.campaign import rows, wait_for, write_campaign
from tests.testing.cli import env, finished, tentacle


def completed_per_slot(db: Path) -> Counter[object]:
    return Counter(r["idx"] for r in rows(db, "status = 'completed'"))


def listed(db: Path, cwd: Path) -> dict[str, object]:
    rc, out, err = finished(tentacle("results", "list", "--db", str(db), "--json", cwd=cwd))
    assert rc == 0, err
    (campaign,) = json.loads(out)["campaigns"]
    return campaign


def flat(text: str) -> str:
    """The text without line breaks or spaces (rich may wrap a message anywhere)."""
    return "".join(text.split())


@pytest.mark.slow
def test_two_first_runs_at_once_one_runs_the_other_is_refused(tmp_path: Path) -> None:
    path = write_campaign(tmp_path, trials=3)
    procs = [tentacle("run", str(path), cwd=tmp_path) for _ in range(2)]
    results = [finished(p) for p in procs]
    codes = sorted(rc for rc, _, _ in results)
    errs = "\n".join(err for _, _, err in results)
    assert codes == [0, 2], errs[-4000:]
    assert "Traceback" not in errs
    (_, _, refused) = next(r for r in results if r[0] == 2)
    assert "alreadyexists" in flat(refused) or "runninginanotherprocess" in flat(refused)
    db = tmp_path / "r.db"
    assert completed_per_slot(db) == {0: 1, 1: 1, 2: 1}  # every slot run once, to the budget


@pytest.mark.slow
def test_resume_while_running_is_refused_and_the_run_goes_on(tmp_path: Path) -> None:
    # Long real-time trials: the run is still going when the resume (torch and all) starts.
    path = write_campaign(tmp_path, query="&realtime=1", trials=3, cycles=15)
    db = tmp_path / "r.db"
    first = tentacle("run", str(path), cwd=tmp_path)
    wait_for(lambda: len(rows(db, "status = 'running'")) == 1, first)
    rc, _, err = finished(tentacle("resume", "e2e", "--db", str(db), cwd=tmp_path))
    assert rc == 2, err[-3000:]
    assert "runninginanotherprocess" in flat(err) and "Traceback" not in err
    rc, _, err = finished(first)
    assert rc == 0, err[-3000:]  # the first process was not disturbed
    assert rows(db, "status = 'interrupted'") == []
    assert completed_per_slot(db) == {0: 1, 1: 1, 2: 1}


@pytest.mark.slow
def test_after_kill9_two_resumes_at_once_run_each_slot_once(tmp_path: Path) -> None:
    path = write_campaign(tmp_path, query="&realtime=1", trials=3)
    db = tmp_path / "r.db"
    proc = tentacle("run", str(path), cwd=tmp_path)
    wait_for(lambda: len(rows(db, "status = 'completed'")) >= 1, proc)
    proc.kill()  # SIGKILL: no handler, no clean-up, the lease is never released
    proc.wait()
    # The dead owner's pid is gone on this host: shown stale at once, not running forever.
    assert listed(db, tmp_path)["status"] == "stale"
    procs = [tentacle("resume", "e2e", "--db", str(db), cwd=tmp_path) for _ in range(2)]
    results = [finished(p) for p in procs]
    errs = "\n".join(err for _, _, err in results)
    assert sorted(rc for rc, _, _ in results) == [0, 2], errs[-4000:]
    assert "Traceback" not in errs
    assert completed_per_slot(db) == {0: 1, 1: 1, 2: 1}
    assert listed(db, tmp_path)["status"] == "completed"


@pytest.mark.slow
def test_a_stale_lease_is_taken_over_and_the_old_owner_cannot_write(tmp_path: Path) -> None:
    path = write_campaign(tmp_path, query="&realtime=1", trials=3)
    db = tmp_path / "r.db"
    grace = 2.0
    first = tentacle("run", str(path), "--lease-grace", str(grace), cwd=tmp_path)
    try:
        wait_for(lambda: len(rows(db, "status = 'running'")) == 1, first)
        assert listed(db, tmp_path)["lease"] == "held"
        first.send_signal(signal.SIGSTOP)  # alive, but no longer renewing its lease
        time.sleep(grace + 1.0)
        assert listed(db, tmp_path)["status"] == "stale"
        rc, _, err = finished(tentacle("resume", "e2e", "--db", str(db), cwd=tmp_path))
        assert rc == 0, err[-3000:]
        assert "took over the stale lease" in (tmp_path / "r.log").read_text()
    finally:
        first.send_signal(signal.SIGCONT)
    before = rows(db)
    rc, _, err = finished(first)
    # Woken, the old owner finds its lease gone: it stops and writes nothing more.
    assert rc == 1, err[-3000:]
    assert "lostthecampaign'slease" in flat(err) and "Traceback" not in err
    assert rows(db) == before
    assert completed_per_slot(db) == {0: 1, 1: 1, 2: 1}
    assert listed(db, tmp_path)["status"] == "completed"


HOLD_PORT = """\
import serial, sys, time
port = serial.Serial(sys.argv[1], exclusive=True)
print("held", flush=True)
time.sleep(60)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="needs a Linux pty")
def test_a_serial_port_held_by_another_process_is_refused_before_a_byte_is_sent() -> None:
    from drivers.errors import PortLostError
    from drivers.rig import SerialRig

    master, slave = os.openpty()
    tty.setraw(slave)
    os.set_blocking(master, False)
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD_PORT, os.ttyname(slave)],
        stdout=subprocess.PIPE,
        text=True,
        env=env(),
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        with pytest.raises(PortLostError, match="held by another process"):
            SerialRig(os.ttyname(slave))
        with pytest.raises(BlockingIOError):
            os.read(master, 1024)  # nothing reached the device
    finally:
        holder.kill()
        holder.wait()
        os.close(master)
        os.close(slave)
