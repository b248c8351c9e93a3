"""Read-only access to the results database for the dashboard.

The server must never slow or block the campaign writing the database (optuna-dashboard's
users lost studies to a dashboard that held their SQLite file). So:

- an SQLite file is opened through a URI with ``mode=ro``: SQLite itself refuses any write
  on these connections, and nothing here issues a ``PRAGMA journal_mode`` (the writer put
  the file in WAL mode; a WAL reader reads a snapshot and takes no lock the writer waits on);
- ``PRAGMA query_only`` as a second guard; every read is its own short transaction (each
  :class:`~orchestrator.store.Store` method opens and closes one);
- any other URL (PostgreSQL) is used as given, its sessions marked read-only.

An older schema is read as it is, as the read-only ``tentacle results`` commands read it
(upgrading it would be a write, left to the next ``tentacle run``): what it has no table
for (the workers of a database from before several rigs) reads as absent.
"""

from __future__ import annotations

import dataclasses
import json
import sqlite3
import threading
import urllib.parse
from pathlib import Path
from typing import Any

from sqlalchemy import Engine, create_engine, event, func, null, select
from sqlalchemy.engine import URL, make_url
from sqlalchemy.exc import ArgumentError, DatabaseError
from sqlalchemy.pool import QueuePool

from orchestrator.store import schema
from orchestrator.store.audit import AuditRecord, TrialMarks, marks
from orchestrator.store.models import AuditEntry, Campaign, Trial, TrialLease
from orchestrator.store.store import BUSY_TIMEOUT_MS, Store, StoreError, TrialRecord

# TrialRecord fields read from a JSON column (the Store's mapping; a test checks that
# ReadOnlyDatabase.trials and Store.trials give equal records).
_JSON_COLUMNS = {
    "scores": "scores_json",
    "proposal": "proposal_json",
    "recording_meta": "recording_json",
    "quality_reasons": "quality_reasons",
}
# From the audit log, not from a trials column (store/audit.py marks).
_MARKS = ("excluded", "notes")
_TRIAL_FIELDS = tuple(f.name for f in dataclasses.fields(TrialRecord) if f.name not in _MARKS)


def db_url(db: str) -> str:
    """A plain path means an SQLite file (as ``tentacle results --db``)."""
    return db if "://" in db else f"sqlite:///{db}"


def _sqlite_ro_engine(path: Path) -> Engine:
    uri = f"file:{urllib.parse.quote(str(path.resolve()))}?mode=ro"

    def connect() -> sqlite3.Connection:
        conn = sqlite3.connect(
            uri, uri=True, timeout=BUSY_TIMEOUT_MS / 1000, check_same_thread=False
        )
        conn.isolation_level = None  # SQLAlchemy's "begin" event below issues BEGIN
        conn.execute(f"PRAGMA busy_timeout={BUSY_TIMEOUT_MS}")
        conn.execute("PRAGMA query_only=ON")
        return conn

    engine = create_engine("sqlite://", creator=connect, poolclass=QueuePool, pool_size=4)

    @event.listens_for(engine, "begin")
    def _on_begin(conn: Any) -> None:
        conn.exec_driver_sql("BEGIN")  # deferred: a reader takes no write lock

    return engine


class ReadOnlyDatabase:
    """A :class:`Store` over read-only connections, plus the cheap queries live pages poll."""

    def __init__(self, db: str) -> None:
        try:
            self.url: URL = make_url(db_url(db))
        except ArgumentError:
            raise StoreError(f"--db {db!r}: not an SQLAlchemy URL") from None
        self.shown = self.url.render_as_string(hide_password=True)
        if self.url.get_backend_name() == "sqlite":
            path = Path(self.url.database or "")
            if not self.url.database or self.url.database == ":memory:":
                raise StoreError(f"--db {db!r}: the dashboard needs a database file")
            if not path.is_file():
                raise StoreError(f"no database at {path} (run a campaign first, or name one)")
            self.engine = _sqlite_ro_engine(path)
        else:
            self.engine = create_engine(self.url, execution_options={"postgresql_readonly": True})
        self.revision = self._check_schema()
        self.store = Store(self.url, self.engine, self.engine, readonly=True)
        self.store.revision = self.revision  # the Store reads what this revision has
        self._lock = threading.Lock()
        self._trials: dict[int, tuple[dict[str, Any], list[TrialRecord]]] = {}

    def _check_schema(self) -> str:
        try:
            with self.engine.connect() as conn:
                revision = schema.current_revision(conn)
        except DatabaseError as exc:
            raise StoreError(f"cannot open {self.shown}: {exc.orig}") from None
        except schema.SchemaTooNew as exc:
            raise StoreError(f"{self.shown}: {exc}") from None
        if revision is None:
            raise StoreError(f"{self.shown} is not a tentacle results database")
        try:
            schema.check_revision(revision)
        except schema.SchemaTooNew as exc:
            raise StoreError(f"{self.shown}: {exc}") from None
        return revision

    def fingerprint(self, campaign_id: int | None = None) -> dict[str, Any]:
        """What changes whenever a trial or a campaign row is written (one small query)."""
        trials = select(func.count(Trial.id), func.max(Trial.id), func.max(Trial.finished_at))
        campaigns = select(func.count(Campaign.id), func.max(Campaign.updated_at))
        if campaign_id is not None:
            trials = trials.where(Trial.campaign_id == campaign_id)
            campaigns = campaigns.where(Campaign.id == campaign_id)
        audit = select(func.max(AuditEntry.id))
        if campaign_id is not None:
            audit = audit.where(AuditEntry.campaign_id == campaign_id)
        with self.engine.connect() as conn:
            n, last_id, last_finished = conn.execute(trials).one()
            n_campaigns, updated = conn.execute(campaigns).one()
            last_audit = conn.execute(audit).scalar() if self._has_audit else None
        return {
            "last_audit_id": last_audit,
            "attempts": n,
            "last_trial_id": last_id,
            "last_finished_at": None if last_finished is None else str(last_finished),
            "campaigns": n_campaigns,
            "campaign_updated_at": None if updated is None else str(updated),
        }

    def trials(self, campaign_id: int) -> list[TrialRecord]:
        """``Store.trials``, read with SQLAlchemy Core (the ORM costs ~0.4 ms a row) and
        kept until the campaign's fingerprint changes: polling a 3,000-trial campaign then
        costs one small query, not 3,000 rows."""
        key = self.fingerprint(campaign_id)
        with self._lock:
            cached = self._trials.get(campaign_id)
            if cached is not None and cached[0] == key:
                return cached[1]
        table = Trial.__table__
        # The swimming speed's column only from its revision on (an older file lacks it).
        swim = schema.reached(self.revision, schema.SWIM_REVISION)
        columns = [c for c in table.c if swim or c.name != "swim_speed_m_s"]
        if schema.reached(self.revision, schema.WORKERS_REVISION):
            leases = TrialLease.__table__
            stmt = (
                select(*columns, leases.c.worker)  # the worker that ran it (as Store.trials)
                .outerjoin(leases, leases.c.trial_id == table.c.id)
                .where(table.c.campaign_id == campaign_id)
                .order_by(table.c["index"], table.c.attempt)
            )
        else:  # no trial_leases table yet: every trial was a single rig's
            stmt = (
                select(*columns, null().label("worker"))
                .where(table.c.campaign_id == campaign_id)
                .order_by(table.c["index"], table.c.attempt)
            )
        with self.engine.connect() as conn:
            rows = conn.execute(stmt).mappings().all()
            found = self._marks(conn, campaign_id)
        none = TrialMarks()
        records = [_record(row, found.get(row["index"], none)) for row in rows]
        with self._lock:
            self._trials[campaign_id] = (key, records)
        return records

    @property
    def _has_audit(self) -> bool:
        return schema.reached(self.revision, schema.AUDIT_REVISION)

    def _marks(self, conn: Any, campaign_id: int) -> dict[int, TrialMarks]:
        """Each trial index's exclusion and notes (none before the audit log's revision)."""
        if not self._has_audit:
            return {}
        t = AuditEntry.__table__
        stmt = select(t).where(t.c.campaign_id == campaign_id).order_by(t.c.id)
        names = [f.name for f in dataclasses.fields(AuditRecord)]
        log = [AuditRecord(**{n: r[n] for n in names}) for r in conn.execute(stmt).mappings()]
        return marks(log)

    def close(self) -> None:
        self.engine.dispose()


def _record(row: Any, m: TrialMarks) -> TrialRecord:
    values = {}
    for name in _TRIAL_FIELDS:
        column = _JSON_COLUMNS.get(name)
        if column is None:
            values[name] = row.get(name)  # swim_speed_m_s: None before its revision
        else:
            text = row[column]
            values[name] = None if text is None else json.loads(text)
    return TrialRecord(**values, excluded=m.excluded, notes=m.notes)
