"""The Store's sessions: one write engine and one read engine, transactions, errors.

:class:`StoreBase` is what the campaign writes, the trial writes and the reads
(``campaigns.py``, ``trials.py``, ``reads.py``) share; ``store.Store`` is all of them,
plus opening a database. Its transactions, ``writing()`` and ``reading()``, are public:
code that needs several statements in one transaction (claims.py, worker.py, a benchmark's
bulk load) uses them, never a private attribute of the Store.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TypeVar

from sqlalchemy import Engine, create_engine
from sqlalchemy.engine import URL
from sqlalchemy.exc import DatabaseError, DBAPIError, IntegrityError
from sqlalchemy.orm import Session, sessionmaker
from sqlalchemy.pool import NullPool

from orchestrator.store import leases, schema
from orchestrator.store.diagnose import explain_database_error
from orchestrator.store.errors import DatabaseUnavailable, NotFound, StoreError
from orchestrator.store.models import Campaign, Trial
from orchestrator.store.outage import OutageSeen, is_outage, waited_out

T = TypeVar("T")

BUSY_TIMEOUT_MS = 30_000  # a writer waits this long for another writer before giving up


def _is_sqlite(url: URL) -> bool:
    return url.get_backend_name() == "sqlite"


def _readonly_engine(path: Path) -> Engine:
    """An engine on an existing SQLite file opened ``mode=ro``: it cannot write a byte."""
    import sqlite3
    from urllib.parse import quote

    uri = f"file:{quote(str(path.resolve()))}?mode=ro"

    def connect() -> sqlite3.Connection:
        return sqlite3.connect(
            uri, uri=True, timeout=BUSY_TIMEOUT_MS / 1000, check_same_thread=False
        )

    return create_engine("sqlite://", creator=connect, poolclass=NullPool)


def _sqlite_path(url: URL) -> Path | None:
    db = url.database
    if not db or db == ":memory:" or db.startswith("file:"):
        return None
    return Path(db)


class StoreBase:
    """Sessions, the lease fence and error translation, shared by the Store's parts."""

    def __init__(
        self, url: URL, write_engine: Engine, read_engine: Engine, *, readonly: bool = False
    ) -> None:
        self.url = url
        self.readonly = readonly
        self.revision: str | None = None
        self._write = sessionmaker(write_engine, expire_on_commit=False)
        self._read = sessionmaker(read_engine, expire_on_commit=False)
        self._engines = (write_engine, read_engine)
        self._fence: leases.Lease | None = None  # every write checks it (see leases.py)
        # More checks every fenced write runs (a worker's trial lease: store/claims.py).
        self.fences: list[Callable[[Session], None]] = []
        # How long a write or read waits out an outage (the campaign's database_outage_s);
        # 0: at once. _opened: the database answered once, so a refusal now is an outage.
        self.outage_s = 0.0
        self._opened = False

    def _database_error(self, doing: str, exc: DatabaseError) -> StoreError | DatabaseUnavailable:
        """The error to raise: DatabaseUnavailable for an outage (resumable), else a
        StoreError that names the file, the original cause and what to do about it."""
        if not _is_sqlite(self.url):
            from orchestrator.store.server import explain_server_error

            text = explain_server_error(doing, self._shown(), exc.orig)
        else:
            path = _sqlite_path(self.url)
            text = explain_database_error(doing, self._shown(), path, exc.orig)
        if isinstance(exc, DBAPIError) and is_outage(exc, opened=self._opened):
            return DatabaseUnavailable(text)
        return StoreError(text)

    def _shown(self) -> str:
        return self.url.render_as_string(hide_password=True)

    def close(self) -> None:
        for engine in dict.fromkeys(self._engines):
            engine.dispose()

    @contextmanager
    def writing(self, *, fenced: bool = True) -> Iterator[Session]:
        """One write transaction (committed on leaving the block, rolled back on an error);
        ``fenced``: first check that this store's leases are still its own (LeaseLost)."""
        try:
            with self._begun(self._write, "write to") as session:
                if fenced and self._fence is not None:
                    leases.check(session, self._fence)
                for fence in self.fences if fenced else ():
                    fence(session)
                yield session
                session.commit()
        except IntegrityError:
            raise
        except DatabaseError as exc:
            raise self._database_error("write to", exc) from exc

    @contextmanager
    def reading(self) -> Iterator[Session]:
        """One read transaction: one consistent view of the database for the block."""
        try:
            with self._begun(self._read, "read from") as session:
                yield session
                session.commit()
        except DatabaseError as exc:
            raise self._database_error("read from", exc) from exc

    def _begun(self, maker: sessionmaker[Session], doing: str) -> Session:
        """A session whose transaction has begun on a live connection (for SQLite: with
        the write lock taken). An outage is waited out for ``outage_s``, so a trial's
        data, held by the caller meanwhile, is written once the database is back; the
        first DatabaseUnavailable spends the wait: what follows it (closing the run)
        fails at once instead of waiting again."""

        def attempt() -> Session:
            session = maker()
            try:
                session.begin()
                session.connection()  # connects (pre-ping), and runs BEGIN [IMMEDIATE]
                return session
            except DatabaseError as exc:
                session.close()
                error = self._database_error(doing, exc)
                if isinstance(error, DatabaseUnavailable):
                    raise OutageSeen(error) from exc
                raise error from exc

        try:
            return waited_out(attempt, self.outage_s, f"{doing} {self._shown()}")
        except DatabaseUnavailable:
            self.outage_s = 0.0
            raise

    def _whole_write(self, write: Callable[[], T], what: str) -> T:
        """``write()``, one whole transaction, run again when an outage cut it off midway
        (rolled back: nothing of it is in the database) until ``outage_s`` is spent."""

        def attempt() -> T:
            try:
                return write()
            except DatabaseUnavailable as exc:
                if self.outage_s <= 0:
                    raise  # the wait is spent (or none was asked for)
                raise OutageSeen(exc) from exc

        return waited_out(attempt, self.outage_s, what)

    @property
    def _has_leases(self) -> bool:
        """Whether the schema has the lease and provenance tables (0002 or a later one)."""
        return schema.reached(self.revision, schema.LEASE_REVISION)

    @property
    def lease(self) -> leases.Lease | None:
        """The lease this store holds (and fences its writes with), if any."""
        return self._fence

    @staticmethod
    def _campaign_row(s: Session, campaign_id: int) -> Campaign:
        row = s.get(Campaign, campaign_id)
        if row is None:
            raise NotFound(f"campaign_id: no campaign with id {campaign_id}")
        return row

    @staticmethod
    def _trial_row(s: Session, trial_id: int) -> Trial:
        row = s.get(Trial, trial_id)
        if row is None:
            raise NotFound(f"trial_id: no trial with id {trial_id}")
        return row
