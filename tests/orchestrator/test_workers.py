"""Several workers on one campaign, as real processes: kill -9, re-run, rejoin, one port each.

Independent truths: the workers are real ``tentacle run --worker`` subprocesses on
real-time simulated rigs, sharing a real PostgreSQL server (tests/testing/postgres.py) or an
SQLite file; one is killed with SIGKILL at a moment drawn at random while it runs a trial
(no handler runs, nothing is closed); what they all left is read back with psycopg or
sqlite3 directly. The serial port is a real pty with the simulated firmware on its far end.
"""

from __future__ import annotations

import json
import os
import random
import signal
import sys
import time
from collections import Counter
from pathlib import Path

import pytest

from tests.testing.cli import finished, tentacle
from tests.testing.postgres import PostgresServer
from tests.testing.workers import Rows, wait_until, worker, write


@pytest.mark.slow
def test_kill9_of_one_worker_of_three_loses_no_trial_and_runs_no_slot_twice(
    postgres_server: PostgresServer, postgres_url: str, tmp_path: Path
) -> None:
    budget = 6
    path = write(tmp_path, trials=budget, cycles=3)
    rows = Rows(postgres_server, postgres_url, tmp_path)
    rng = random.Random(int(os.environ.get("TENTACLE_KILL_SEED", time.time_ns() % 10_000)))
    procs = {n: worker(path, n, postgres_url, tmp_path) for n in ("a", "b", "c")}
    victim = "b"
    wait_until(
        lambda: [r for r in rows() if r[3] == "running" and r[4] == victim], list(procs.values())
    )
    time.sleep(rng.uniform(0.0, 1.5))  # a random moment of its trial (or just after it)
    procs[victim].kill()  # SIGKILL: no clean-up, its leases are never released
    procs[victim].wait()  # reaped: its pid is gone, so its leases are stale at once
    killed_rows = [r for r in rows() if r[4] == victim and r[3] == "running"]
    rc, out, err = finished(
        tentacle("results", "list", "--db", postgres_url, "--json", cwd=tmp_path)
    )
    assert rc == 0, err
    (listed,) = json.loads(out)["campaigns"]
    states = {w["name"]: w["state"] for w in listed["workers"]}
    assert states["b"] == "stale"  # its process is gone: shown stale, not running
    assert listed["status"] == "running"  # a and c still renew their heartbeats
    # Another worker settles the dead worker's trial as interrupted and re-runs the slot.
    if killed_rows:
        killed = killed_rows[0]
        wait_until(
            lambda: [r for r in rows() if r[1] == killed[1] and r[2] > killed[2]],
            [procs["a"], procs["c"]],
        )
    else:
        killed = None  # it was killed between two trials: nothing of it was running
    procs["b2"] = worker(path, victim, postgres_url, tmp_path)  # the same worker, restarted
    results = {n: finished(p) for n, p in procs.items() if n != victim}
    for name, (rc, _, err) in results.items():
        assert rc == 0, f"{name}: {err[-3000:]}"
        assert "Traceback" not in err
    final = rows()
    completed = Counter(r[1] for r in final if r[3] == "completed")
    assert completed == dict.fromkeys(range(budget), 1)  # every slot once, none lost or twice
    assert all(r[3] in ("completed", "interrupted") for r in final), final
    if killed is not None:
        (settled,) = [r for r in final if r[0] == killed[0]]
        assert settled[3] == "interrupted"
        rerun = [r for r in final if r[1] == killed[1] and r[3] == "completed"]
        assert rerun and rerun[0][2] > killed[2]
    workers = rows("SELECT name, token, stopped_at FROM campaign_workers ORDER BY name")
    assert [(w[0], w[1]) for w in workers] == [("a", 1), ("b", 2), ("c", 1)]  # b rejoined
    assert all(w[2] is not None for w in workers)  # every live worker left cleanly
    status = rows("SELECT status FROM campaigns")
    assert status == [("completed",)]


def test_two_workers_on_one_serial_port_the_second_is_refused(tmp_path: Path) -> None:
    from drivers.sim.twin import Twin
    from tests.testing.pty_device import firmware_on_a_pty, unplug

    if not sys.platform.startswith("linux"):
        pytest.skip("needs a Linux pty")
    twin = Twin.from_preset("dragonskin", seed=3)
    device, master, slave = firmware_on_a_pty(twin)
    port = os.ttyname(slave)
    path = write(tmp_path, trials=2, cycles=2)
    db = str(tmp_path / "r.db")
    rows = Rows(None, db, tmp_path)
    first = tentacle("run", str(path), "--worker", "one", "--rig", port, "--db", db, cwd=tmp_path)
    try:
        # Joined: it opened (and locked) the port before it touched the database. Stopped
        # there, it keeps the port held whatever the far end does (the pty firmware is slow
        # on a loaded machine, and a stalled rig is closed and reopened).
        wait_until(lambda: rows("SELECT name FROM campaign_workers"), [first])
        first.send_signal(signal.SIGSTOP)
        rc, _, err = finished(
            tentacle("run", str(path), "--worker", "two", "--rig", port, "--db", db, cwd=tmp_path)
        )
        assert rc == 2, err[-3000:]
        text = " ".join(err.split())
        assert "another process has it open" in text and "Traceback" not in err
        # Refused before it touched anything: no worker row, no trial of its own.
        assert rows("SELECT name FROM campaign_workers") == [("one",)]
        assert [r for r in rows() if r[4] == "two"] == []
    finally:
        first.send_signal(signal.SIGCONT)
        first.kill()
        first.wait()
        unplug(device, master)
        os.close(slave)
