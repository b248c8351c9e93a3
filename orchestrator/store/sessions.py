"""The Store's sessions: one write engine and one read engine, transactions, errors.

:class:`StoreBase` is what the campaign writes, the trial writes and the reads
(``campaigns.py``, ``trials.py``, ``reads.py``) share; ``store.Store`` is all of them,
plus opening a database.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from sqlalchemy import Engine, create_engine
from sqlalchemy.engine import URL
from sqlalchemy.exc import DatabaseError, IntegrityError
from sqlalchemy.orm import Session, sessionmaker
from sqlalchemy.pool import NullPool

from orchestrator.store import leases, schema
from orchestrator.store.diagnose import explain_database_error
from orchestrator.store.errors import NotFound, StoreError
from orchestrator.store.models import Campaign, Trial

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

    def _database_error(self, doing: str, exc: DatabaseError) -> StoreError:
        """A StoreError that names the file, the original cause and what to do about it."""
        if not _is_sqlite(self.url):
            from orchestrator.store.server import explain_server_error

            return StoreError(explain_server_error(doing, self._shown(), exc.orig))
        path = _sqlite_path(self.url)
        return StoreError(explain_database_error(doing, self._shown(), path, exc.orig))

    def _shown(self) -> str:
        return self.url.render_as_string(hide_password=True)

    def close(self) -> None:
        for engine in dict.fromkeys(self._engines):
            engine.dispose()

    @contextmanager
    def _writing(self, *, fenced: bool = True) -> Iterator[Session]:
        try:
            with self._write() as session, session.begin():
                if fenced and self._fence is not None:
                    leases.check(session, self._fence)
                for fence in self.fences if fenced else ():
                    fence(session)
                yield session
        except IntegrityError:
            raise
        except DatabaseError as exc:
            raise self._database_error("write to", exc) from exc

    @contextmanager
    def _reading(self) -> Iterator[Session]:
        try:
            with self._read() as session, session.begin():
                yield session
        except DatabaseError as exc:
            raise self._database_error("read from", exc) from exc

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
