"""When the database stops answering: which errors are an outage, and waiting one out.

A PostgreSQL server restarting, the network to it gone, or an SQLite write lock held past
the busy timeout is not bad input: the same write goes through once the database is back.
The store waits for it with a bounded exponential back-off (``Store.outage_s``, from the
campaign file's ``database_outage_s``) and, when the wait is spent, raises
DatabaseUnavailable (exit 75: resumable), never StoreError (exit 2: bad input).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TypeVar

from sqlalchemy.exc import DBAPIError

from orchestrator.store.errors import DatabaseUnavailable

log = logging.getLogger("tentacle.campaign")

FIRST_DELAY_S = 0.2
MAX_DELAY_S = 5.0
# PostgreSQL's connection-exception class, and the server shutting down or starting up.
_PG_OUTAGE_STATES = ("57P01", "57P02", "57P03")
_SQLITE_BUSY = ("SQLITE_BUSY", "SQLITE_LOCKED")

T = TypeVar("T")

# Set by a campaign run (runner.run_campaign): true once a stop was asked for (Ctrl-C,
# SIGTERM). From then on nothing waits for the database: not an outage's back-off here,
# not another process's SQLite lock (lock_wait.py).
_give_up: Callable[[], bool] | None = None


def give_up_when(predicate: Callable[[], bool] | None) -> None:
    """From now on (None: no longer) a wait for the database ends once this is true."""
    global _give_up
    _give_up = predicate


def giving_up() -> bool:
    """Whether a stop was asked for, so that no wait for the database should go on."""
    return _give_up is not None and _give_up()


def is_outage(exc: DBAPIError, *, opened: bool) -> bool:
    """Whether ``exc`` means "the database is not answering now" rather than a fault.

    A server that refuses the very first connection is a wrong URL until shown otherwise
    (``opened`` False): only a database that answered before has an outage.
    """
    orig = exc.orig
    if getattr(orig, "sqlite_errorname", None) in _SQLITE_BUSY:
        return True  # locked by another writer past the busy timeout, even at opening
    if not opened:
        return False
    if exc.connection_invalidated:
        return True  # SQLAlchemy's own test: the driver says the connection is gone
    if not type(orig).__module__.startswith("psycopg"):
        return False
    import psycopg

    state = getattr(orig, "sqlstate", None)
    return isinstance(orig, psycopg.OperationalError) and (
        state is None or state.startswith("08") or state in _PG_OUTAGE_STATES
    )


def waited_out(attempt: Callable[[], T], give_up_after_s: float, what: str) -> T:
    """``attempt()``, tried again on an outage (``OutageSeen``) with back-off doubling from
    FIRST_DELAY_S to MAX_DELAY_S, until ``give_up_after_s`` have passed or a stop was asked
    for; then its error."""
    deadline = time.monotonic() + give_up_after_s
    delay = FIRST_DELAY_S
    while True:
        try:
            return attempt()
        except OutageSeen as seen:
            left = deadline - time.monotonic()
            if left <= 0 or giving_up():
                raise seen.error from seen.error.__cause__
            log.warning("%s: the database does not answer (%s); trying again", what, seen.error)
            time.sleep(min(delay, left))
            delay = min(delay * 2, MAX_DELAY_S)


class OutageSeen(Exception):
    """An attempt met an outage; ``error`` is what to raise if the wait is spent."""

    def __init__(self, error: Exception) -> None:
        super().__init__(str(error))
        self.error = error


@contextmanager
def resumable(where: str, outage_s: float, command: str) -> Iterator[None]:
    """A run whose database stayed away: DatabaseUnavailable saying how long it waited and
    the ``command`` that resumes it."""
    try:
        yield
    except DatabaseUnavailable as exc:
        raise DatabaseUnavailable(
            f"{where}: {exc}; stopped after waiting {outage_s:g} s (database_outage_s); "
            f"resumable: {command}"
        ) from None
