"""A database that stops answering is an outage, waited out, never "bad input" (issue 25).

Before, a PostgreSQL restart made every worker exit at once with status 2 and left its trial
``running``. Independent truths: a real PostgreSQL server of the test's own (not the
session's) stopped with ``pg_ctl -m fast`` (what a restart does to every connection) and
started again; real ``tentacle run --worker`` subprocesses on a real-time simulated rig; the
rows read back with psycopg; and a real SQLite write lock held by a second connection.
"""

from __future__ import annotations

import subprocess
import time
from collections import Counter
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from orchestrator.errors import RESUMABLE_EXIT, UserInputError
from tests.testing.cli import finished, tentacle
from tests.testing.postgres import PostgresMissing, PostgresServer, running_server
from tests.testing.workers import QUERY, Rows, wait_until, worker, write

BUDGET = 4


@pytest.fixture
def own_server() -> Iterator[PostgresServer]:
    """A PostgreSQL server this test alone may stop and start."""
    try:
        with running_server() as server:
            yield server
    except PostgresMissing as exc:
        pytest.fail(f"PostgreSQL is needed for the outage tests: {exc}")


def _campaign(folder: Path, outage_s: float) -> Path:
    path = write(folder, trials=BUDGET, cycles=3)
    path.write_text(path.read_text() + f"database_outage_s: {outage_s}\n")
    return path


def _completed_once(rows: Rows) -> list[tuple[object, ...]]:
    final = rows(QUERY)
    completed = Counter(r[1] for r in final if r[3] == "completed")
    assert completed == dict.fromkeys(range(BUDGET), 1), final  # none lost, none twice
    assert not [r for r in final if r[3] == "running"], final
    return final


def _outage_during_a_trial(server: PostgresServer, rows: Rows, procs: list) -> None:
    """Stop the server while the worker runs a trial (after one is stored)."""
    wait_until(lambda: [r for r in rows(QUERY) if r[3] == "completed"], procs)
    wait_until(lambda: [r for r in rows(QUERY) if r[3] == "running"], procs)
    server.stop()


def _stopped_resumable(
    server: PostgresServer, folder: Path, start: Callable[[Path, str], subprocess.Popen[str]]
) -> tuple[str, Path, Rows, str]:
    """``start(campaign file, database url)``, then the server stopped mid-trial for longer
    than the 3 s outage window: the run exits resumable, neither a traceback nor bad input.
    (url, campaign file, its rows, stderr with rich's wrapping undone)."""
    url = server.new_database()
    rows = Rows(server, url, folder)
    path = _campaign(folder, outage_s=3)
    proc = start(path, url)
    _outage_during_a_trial(server, rows, [proc])
    try:
        rc, _out, err = finished(proc, timeout=120)
    finally:
        server.start()
    flat = " ".join(err.split())
    assert rc == RESUMABLE_EXIT, flat[-3000:]
    assert "Traceback" not in err
    assert "error:" not in flat  # not reported as bad input
    return url, path, rows, flat


@pytest.mark.slow
def test_a_restart_shorter_than_the_window_loses_nothing(
    own_server: PostgresServer, tmp_path: Path
) -> None:
    url = own_server.new_database()
    rows = Rows(own_server, url, tmp_path)
    proc = worker(_campaign(tmp_path, outage_s=60), "a", url, tmp_path)
    _outage_during_a_trial(own_server, rows, [proc])
    time.sleep(8)  # down for longer than the trial takes: its close meets the outage
    own_server.start()
    rc, _out, err = finished(proc)
    assert rc == 0, err[-3000:]
    assert "Traceback" not in err
    final = _completed_once(rows)
    assert all(r[3] == "completed" for r in final), final  # not even one attempt lost
    log = (tmp_path / "tentacle-shared.log").read_text()
    assert "the database does not answer" in log  # the outage was met, and waited out


@pytest.mark.slow
def test_an_outage_longer_than_the_window_stops_resumable_and_resume_completes(
    own_server: PostgresServer, tmp_path: Path
) -> None:
    url, path, rows, flat = _stopped_resumable(
        own_server, tmp_path, lambda path, url: worker(path, "a", url, tmp_path)
    )
    assert "database unavailable:" in flat and "resumable: tentacle run" in flat, flat
    rc, _out, err = finished(worker(path, "a", url, tmp_path))  # the hint's command
    assert rc == 0, err[-3000:]
    _completed_once(rows)


def test_an_sqlite_lock_past_the_busy_timeout_is_an_outage_not_bad_input(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import sqlite3
    import threading

    from orchestrator.store import store as store_module
    from orchestrator.store.errors import DatabaseUnavailable

    monkeypatch.setattr(store_module, "BUSY_TIMEOUT_MS", 300)  # SQLite's own wait: short
    db = tmp_path / "r.db"
    with store_module.Store.open(f"sqlite:///{db}") as store:
        holder = sqlite3.connect(db, isolation_level=None, check_same_thread=False)
        holder.execute("BEGIN IMMEDIATE")  # another process's write lock, held
        try:
            with pytest.raises(DatabaseUnavailable) as refused:
                store.create_campaign("c", "name: c\n", "h", "0.1.0")
            assert not isinstance(refused.value, UserInputError)
            store.outage_s = 10.0  # a campaign waits it out: the lock goes after 1.5 s
            threading.Timer(1.5, holder.execute, ("ROLLBACK",)).start()
            record = store.create_campaign("c", "name: c\n", "h", "0.1.0")
        finally:
            time.sleep(1.6)
            holder.close()
    with sqlite3.connect(db) as conn:
        assert conn.execute("SELECT id, name FROM campaigns").fetchall() == [(record.id, "c")]


@pytest.mark.slow
def test_a_single_rig_run_stops_resumable_and_tentacle_resume_completes(
    own_server: PostgresServer, tmp_path: Path
) -> None:

    def single_rig(path: Path, url: str) -> subprocess.Popen[str]:
        path.write_text(path.read_text().replace("max_concurrent: 3", "max_concurrent: 1"))
        return tentacle("run", str(path), "--db", url, cwd=tmp_path)

    url, _path, rows, flat = _stopped_resumable(own_server, tmp_path, single_rig)
    assert "resumable: tentacle resume shared --db" in flat, flat
    rc, _out, err = finished(tentacle("resume", "shared", "--db", url, cwd=tmp_path))
    assert rc == 0, err[-3000:]
    _completed_once(rows)
