"""The Store: the results database's one public face (campaigns, trials, blobs, rescores).

One writer (the running campaign) and any number of readers (``tentacle results ...``,
notebooks). SQLite runs in WAL mode with a busy timeout so a reader never blocks the writer;
writes take the write lock up front (``BEGIN IMMEDIATE``) so two writers queue rather than
deadlock. A trial's row, its scores and its raw blobs are written in one transaction:
either all of it is there, or none.

The records handed out are frozen dataclasses, not ORM objects, so nothing a caller holds
reaches back into a session.

Split by job: ``sessions.py`` (engines, transactions, errors), ``campaigns.py`` (campaign
records, leases, provenance), ``trials.py`` with ``trial_columns.py`` (trial writes),
``reads.py`` (trial reads), ``audit.py`` (the audit log: exclusions, notes),
``imports.py`` (trials entered from a file), ``records.py`` (the records), ``errors.py``
(named errors). This module opens a database and re-exports the names it always had.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import URL, make_url
from sqlalchemy.exc import ArgumentError, DatabaseError
from sqlalchemy.pool import StaticPool

from orchestrator.faults import FAULT_FIELDS
from orchestrator.store import schema
from orchestrator.store.audit import AuditStore
from orchestrator.store.blobs import jsonable
from orchestrator.store.campaigns import CampaignStore
from orchestrator.store.diagnose import readonly_culprit, readonly_message
from orchestrator.store.errors import (
    BadStatus,
    CampaignExists,
    DuplicateCampaign,
    NotFound,
    StoreError,
    TrialClosed,
)
from orchestrator.store.imports import ImportStore
from orchestrator.store.lock_wait import SLICE_MS, begin_immediate
from orchestrator.store.reads import TrialReads
from orchestrator.store.records import CampaignRecord, RescoreRecord, TrialRecord, utcnow
from orchestrator.store.sessions import (
    BUSY_TIMEOUT_MS,
    _is_sqlite,
    _readonly_engine,
    _sqlite_path,
)
from orchestrator.store.trials import TrialStore


class Store(CampaignStore, TrialStore, TrialReads, AuditStore, ImportStore):
    """The results database. Open with ``Store.open(url)``; close with ``close()``."""

    # ------------------------------------------------------------------ opening

    @classmethod
    def open(cls, url: str, *, create: bool = True, readonly: bool = False) -> Store:
        """Open (and with ``create`` create or upgrade) the database at an SQLAlchemy URL.

        ``readonly`` (every query command) opens an SQLite file with ``mode=ro``: nothing
        is created, upgraded or switched to WAL; an older schema is read as it is.
        Raises StoreError when the URL is malformed, the file is missing (without
        ``create``) or unreadable, or the schema is newer than this code's.
        """
        create = create and not readonly
        from orchestrator.database_url import driver_url, in_memory_reason, postgres_reason

        if (bad := postgres_reason(url)) is not None:
            raise StoreError(f"database {bad}")
        try:
            parsed = make_url(driver_url(url))
        except ArgumentError:
            raise StoreError(
                f"--db {url!r}: not an SQLAlchemy URL (expected e.g. 'sqlite:///results.db')"
            ) from None
        path = _sqlite_path(parsed) if _is_sqlite(parsed) else None
        if path is not None:
            if path.is_dir():
                raise StoreError(f"database {url!r}: {path} is a folder, not a database file")
            if not path.exists():
                if not create:
                    raise StoreError(
                        f"no database at {path} (run a campaign first, or name one with --db)"
                    )
                if not path.parent.is_dir():
                    raise StoreError(f"database {url!r}: the folder {path.parent} does not exist")
            culprit = None if readonly else readonly_culprit(path)
            if culprit is not None and (path.exists() or create):
                # Refused before anything runs: a campaign must be able to store its trials.
                raise StoreError(readonly_message(str(path), culprit))
        if (memory := in_memory_reason(driver_url(url))) is not None:
            raise StoreError(f"database {memory}")  # asked of SQLite: no trial would be kept
        ro_path = path if readonly and path is not None else None
        try:
            write_engine = cls._engine(
                parsed, immediate=not readonly, ro_path=ro_path, readonly=readonly
            )
            shared = readonly or parsed.database in (None, "", ":memory:")
            read_engine = write_engine if shared else cls._engine(parsed, immediate=False)
        except ImportError as exc:
            if parsed.get_backend_name() == "postgresql":
                raise StoreError(
                    f"database {parsed.render_as_string(hide_password=True)!r}: PostgreSQL "
                    f"needs the psycopg driver ({exc}); install it with "
                    "`pip install 'psycopg>=3.2'` (the tentacle[postgres] extra)"
                ) from None
            raise StoreError(
                f"database {parsed.render_as_string(hide_password=True)!r}: cannot use this "
                f"URL ({type(exc).__name__}: {exc})"
            ) from None
        except ArgumentError as exc:
            # An unknown dialect, or one whose driver is not installed: the URL is at fault.
            raise StoreError(
                f"database {parsed.render_as_string(hide_password=True)!r}: cannot use this "
                f"URL ({type(exc).__name__}: {exc})"
            ) from None
        store = cls(parsed, write_engine, read_engine, readonly=readonly)
        try:
            store._prepare_schema(create=create, inspect_path=path)
        except BaseException:
            store.close()
            raise
        store._opened = True
        return store

    @staticmethod
    def _engine(
        url: URL, *, immediate: bool, ro_path: Path | None = None, readonly: bool = False
    ) -> Engine:
        if not _is_sqlite(url):
            from orchestrator.store.server import server_engine

            return server_engine(url, readonly=readonly)
        memory = url.database in (None, "", ":memory:")
        if ro_path is not None:
            engine = _readonly_engine(ro_path)
        else:
            engine = create_engine(
                url,
                connect_args={"timeout": BUSY_TIMEOUT_MS / 1000, "check_same_thread": False},
                poolclass=StaticPool if memory else None,
            )
        wal = not memory and ro_path is None

        @event.listens_for(engine, "connect")
        def _on_connect(dbapi_conn: Any, _record: Any) -> None:
            # Let SQLAlchemy, not the driver, decide when a transaction begins (the pysqlite
            # recipe in SQLAlchemy's docs), so BEGIN IMMEDIATE below is really ours.
            dbapi_conn.isolation_level = None
            cur = dbapi_conn.cursor()
            cur.execute(f"PRAGMA busy_timeout={BUSY_TIMEOUT_MS}")
            if wal:
                cur.execute("PRAGMA journal_mode=WAL")
            cur.execute("PRAGMA foreign_keys=ON")
            # FULL: a committed trial survives a power cut (a trial every ~30 s: cheap).
            cur.execute("PRAGMA synchronous=FULL")
            if immediate:  # the writer waits for the lock in slices, so a stop can cut in
                cur.execute(f"PRAGMA busy_timeout={SLICE_MS}")
            cur.close()

        @event.listens_for(engine, "begin")
        def _on_begin(conn: Any) -> None:
            if immediate:
                begin_immediate(conn)
            else:
                conn.exec_driver_sql("BEGIN")

        return engine

    def _prepare_schema(self, *, create: bool, inspect_path: Path | None) -> None:
        try:
            # Look before writing anything: a foreign or newer database is refused untouched
            # (a read-only look at an existing SQLite file never switches it to WAL).
            look = self._engines[1]
            if inspect_path is not None and inspect_path.exists() and not self.readonly:
                look = _readonly_engine(inspect_path)
            try:
                with look.connect() as conn:
                    revision = schema.current_revision(conn)
                    empty = self._is_empty(conn)
            finally:
                if look is not self._engines[1]:
                    look.dispose()
            schema.check_revision(revision)
            self.revision = revision
            if revision == schema.HEAD_REVISION:
                return
            if self.readonly and revision is not None:
                return  # an older schema, read as it is: the new tables are only ever added
            if revision is None and not empty:
                raise StoreError(
                    f"{self._shown()} holds other tables; it is not a tentacle results database"
                )
            if revision is None and not create:
                raise StoreError(f"{self._shown()} holds no tentacle results yet")
            with self._engines[0].begin() as conn:
                # Re-read under the write lock: another process may have upgraded meanwhile.
                schema.check_revision(schema.current_revision(conn))
                schema.upgrade_to_head(conn)
            self.revision = schema.HEAD_REVISION
        except schema.SchemaTooNew as exc:
            raise StoreError(f"{self._shown()}: {exc}") from None
        except DatabaseError as exc:
            raise self._database_error("cannot open", exc) from None

    @staticmethod
    def _is_empty(conn: Any) -> bool:
        from sqlalchemy import inspect

        return not inspect(conn).get_table_names()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def journal_mode(self) -> str:
        """SQLite's journal mode on a fresh connection ('wal' for a file database)."""
        with self._engines[1].connect() as conn:
            return str(conn.exec_driver_sql("PRAGMA journal_mode").scalar())


__all__ = [
    "BUSY_TIMEOUT_MS",
    "FAULT_FIELDS",
    "BadStatus",
    "CampaignExists",
    "CampaignRecord",
    "DuplicateCampaign",
    "NotFound",
    "RescoreRecord",
    "Store",
    "StoreError",
    "TrialClosed",
    "TrialRecord",
    "jsonable",
    "utcnow",
]
