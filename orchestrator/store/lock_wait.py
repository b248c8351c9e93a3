"""Waiting for SQLite's write lock in short slices, so that a stop is never held up by it.

SQLite's own busy timeout sleeps inside one C call, which no signal handler can cut short:
a SIGTERM that arrives while another process holds the write lock would wait out the whole
busy timeout (30 s) on every write, and a stopping campaign makes several (its trial, its
status, its lease). Here the writer's ``BEGIN IMMEDIATE`` waits at most ``SLICE_MS`` in
SQLite and is retried from Python up to the same total (``BUSY_TIMEOUT_MS``), so signal
handlers run in between; and it gives up at once when the campaign's stop predicate
says so (a campaign asked to stop by Ctrl-C or SIGTERM;
store/outage.py :func:`giving_up`).
"""

from __future__ import annotations

import sqlite3
import time
from typing import Any

from orchestrator.store.outage import giving_up
from orchestrator.store.sessions import BUSY_TIMEOUT_MS

SLICE_MS = 200  # SQLite's own wait per try: how soon a signal handler gets to run


def begin_immediate(conn: Any) -> None:
    """``BEGIN IMMEDIATE`` on an SQLAlchemy connection whose SQLite busy timeout is
    ``SLICE_MS``, retried until ``BUSY_TIMEOUT_MS`` in all or a stop; the last failure is
    raised as SQLAlchemy's OperationalError (the store names the lock's holder from it)."""
    deadline = time.monotonic() + BUSY_TIMEOUT_MS / 1000
    raw = conn.connection.driver_connection
    while time.monotonic() < deadline and not giving_up():
        try:
            raw.execute("BEGIN IMMEDIATE")
            return
        except sqlite3.OperationalError as exc:
            if "locked" not in str(exc) and "busy" not in str(exc):
                break  # not the lock: let SQLAlchemy raise it as it is
    conn.exec_driver_sql("BEGIN IMMEDIATE")  # one more slice; raises the wrapped error
