"""The Store: the results database's one public face (campaigns, trials, blobs, rescores).

One writer (the running campaign) and any number of readers (``tentacle results ...``,
notebooks). SQLite runs in WAL mode with a busy timeout so a reader never blocks the writer;
writes take the write lock up front (``BEGIN IMMEDIATE``) so two writers queue rather than
deadlock. A trial's row, its scores and its raw blobs are written in one transaction:
either all of it is there, or none.

The records handed out are frozen dataclasses, not ORM objects, so nothing a caller holds
reaches back into a session.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import json
import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from sqlalchemy import Engine, create_engine, event, func, select
from sqlalchemy.engine import URL, make_url
from sqlalchemy.exc import ArgumentError, DatabaseError, IntegrityError
from sqlalchemy.orm import Session, sessionmaker
from sqlalchemy.pool import NullPool, StaticPool

from orchestrator.errors import UserInputError
from orchestrator.store import leases, schema
from orchestrator.store.blobs import decode_npy, dumps, encode_npy, jsonable, split_arrays
from orchestrator.store.diagnose import (
    explain_database_error,
    readonly_culprit,
    readonly_message,
)
from orchestrator.store.models import (
    CAMPAIGN_STATUSES,
    FINAL_STATUSES,
    TRIAL_STATUSES,
    Blob,
    Campaign,
    CampaignConfigVersion,
    CampaignProvenance,
    Rescore,
    Trial,
)

BUSY_TIMEOUT_MS = 30_000  # a writer waits this long for another writer before giving up

# The link-quality counters of a recording, stored as integer columns of a trial.
FAULT_FIELDS: tuple[str, ...] = (
    "frames_expected",
    "frames_received",
    "frames_dropped",
    "crc_errors",
    "resyncs",
    "stalls",
    "reconnects",
)


class StoreError(UserInputError):
    """The database cannot be opened or used (bad path, not a database, schema too new,
    damaged, read-only, locked, disk full). The CLI exits with 2 and this message."""


class CampaignExists(ValueError):
    """A campaign of this name is in the database already (perhaps created a moment ago)."""


@dataclasses.dataclass(frozen=True)
class CampaignRecord:
    id: int
    name: str
    yaml_text: str
    config_hash: str
    software_version: str
    status: str
    status_reason: str | None
    created_at: dt.datetime
    updated_at: dt.datetime


@dataclasses.dataclass(frozen=True)
class TrialRecord:
    """One trial row. Angles in degrees only where the name says so; everything else SI."""

    id: int
    campaign_id: int
    index: int
    attempt: int
    status: str
    reason: str | None
    frequency_hz: float
    amplitude_deg: float
    ratio: float | None
    offset_deg: float
    objective: float | None
    twi: float | None
    tip_deflection_rad: float | None
    thrust_mean_n: float | None
    thrust_std_n: float | None
    scores: dict[str, Any] | None
    truth_twi: float | None
    truth_tip_deflection_rad: float | None
    truth_thrust_mean_n: float | None
    started_at: dt.datetime | None
    finished_at: dt.datetime | None
    duration_seconds: float | None
    wall_seconds: float | None
    proposal_phase: str | None
    acquisition_value: float | None
    posterior_mean: float | None
    posterior_std: float | None
    overexploit_retries: int | None
    fit_seconds: float | None
    generation_seconds: float | None
    proposal: dict[str, Any] | None
    estimator_hash: str | None
    recording_meta: dict[str, Any] | None
    frames_expected: int | None
    frames_received: int | None
    frames_dropped: int | None
    crc_errors: int | None
    resyncs: int | None
    stalls: int | None
    reconnects: int | None
    servo_tracking_error_rad: float | None
    quality_valid: bool | None
    quality_reasons: list[str] | None

    @property
    def proposal_seconds(self) -> float | None:
        """Time the optimiser spent on this proposal: model fit plus acquisition search."""
        if self.fit_seconds is None and self.generation_seconds is None:
            return None
        return (self.fit_seconds or 0.0) + (self.generation_seconds or 0.0)

    @property
    def has_truth(self) -> bool:
        return self.truth_twi is not None or self.truth_tip_deflection_rad is not None


@dataclasses.dataclass(frozen=True)
class RescoreRecord:
    id: int
    trial_id: int
    estimator_hash: str
    estimator_name: str
    objective: float | None
    twi: float | None
    tip_deflection_rad: float | None
    thrust_mean_n: float | None
    thrust_std_n: float | None
    scores: dict[str, Any] | None
    created_at: dt.datetime


def utcnow() -> dt.datetime:
    """Naive UTC (SQLite has no time zones; every stored instant is UTC)."""
    return dt.datetime.now(dt.UTC).replace(tzinfo=None)


def _loads(text: str | None) -> Any:
    return None if text is None else json.loads(text)


def _copied(record_type: type, row: Any, **decoded: Any) -> Any:
    """A frozen record from an ORM row: every dataclass field copied from the same-named
    column, except those given already decoded (the JSON columns)."""
    names = (f.name for f in dataclasses.fields(record_type) if f.name not in decoded)
    return record_type(**{name: getattr(row, name) for name in names}, **decoded)


def _campaign_record(row: Campaign) -> CampaignRecord:
    return _copied(CampaignRecord, row)


def _trial_record(row: Trial) -> TrialRecord:
    return _copied(
        TrialRecord,
        row,
        scores=_loads(row.scores_json),
        proposal=_loads(row.proposal_json),
        recording_meta=_loads(row.recording_json),
        quality_reasons=_loads(row.quality_reasons),
    )


def _rescore_record(row: Rescore) -> RescoreRecord:
    return _copied(RescoreRecord, row, scores=_loads(row.scores_json))


def _float(value: Any) -> float | None:
    """A finite float or None (a NaN never reaches a column: it would poison queries)."""
    if value is None:
        return None
    out = float(value)
    return out if math.isfinite(out) else None


def _attr(obj: Any, *names: str) -> Any:
    """The first of ``names`` that ``obj`` has (attribute or mapping key), else None."""
    if obj is None:
        return None
    for name in names:
        if isinstance(obj, Mapping):
            if name in obj:
                return obj[name]
        elif hasattr(obj, name):
            return getattr(obj, name)
    return None


def _as_dict(obj: Any) -> dict[str, Any]:
    if obj is None:
        return {}
    if isinstance(obj, Mapping):
        return dict(obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}
    for method in ("as_dict", "to_dict", "model_dump"):
        if hasattr(obj, method):
            return dict(getattr(obj, method)())
    return {k: v for k, v in vars(obj).items() if not k.startswith("_")}


# Score field names as estimators.types.Scores spells them, with tolerated alternatives.
_SCORE_FIELDS: dict[str, tuple[str, ...]] = {
    "twi": ("twi",),
    "tip_deflection_rad": ("tip_deflection_rad", "tip_deflection"),
    "thrust_mean_n": ("thrust_mean_n", "thrust_mean"),
    "thrust_std_n": ("thrust_std_n", "thrust_std"),
}


def _score_columns(scores: Any) -> dict[str, float | None]:
    return {col: _float(_attr(scores, *names)) for col, names in _SCORE_FIELDS.items()}


def _scalars_json(obj: Any) -> str | None:
    """The non-array fields of a scores-like object as JSON (arrays go to blobs)."""
    if obj is None:
        return None
    data = {k: v for k, v in _as_dict(obj).items() if not isinstance(v, np.ndarray)}
    return dumps(data)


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


class Store:
    """The results database. Open with ``Store.open(url)``; close with ``close()``."""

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
        from orchestrator.database_url import driver_url, postgres_reason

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
            if wal:
                cur.execute("PRAGMA journal_mode=WAL")
            cur.execute(f"PRAGMA busy_timeout={BUSY_TIMEOUT_MS}")
            cur.execute("PRAGMA foreign_keys=ON")
            # FULL: a committed trial survives a power cut (a trial every ~30 s: cheap).
            cur.execute("PRAGMA synchronous=FULL")
            cur.close()

        @event.listens_for(engine, "begin")
        def _on_begin(conn: Any) -> None:
            conn.exec_driver_sql("BEGIN IMMEDIATE" if immediate else "BEGIN")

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

    def _database_error(self, doing: str, exc: DatabaseError) -> StoreError:
        """A StoreError that names the file, the original cause and what to do about it."""
        if not _is_sqlite(self.url):
            from orchestrator.store.server import explain_server_error

            return StoreError(explain_server_error(doing, self._shown(), exc.orig))
        path = _sqlite_path(self.url)
        return StoreError(explain_database_error(doing, self._shown(), path, exc.orig))

    @staticmethod
    def _is_empty(conn: Any) -> bool:
        from sqlalchemy import inspect

        return not inspect(conn).get_table_names()

    def _shown(self) -> str:
        return self.url.render_as_string(hide_password=True)

    def close(self) -> None:
        for engine in dict.fromkeys(self._engines):
            engine.dispose()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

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
    def journal_mode(self) -> str:
        """SQLite's journal mode on a fresh connection ('wal' for a file database)."""
        with self._engines[1].connect() as conn:
            return str(conn.exec_driver_sql("PRAGMA journal_mode").scalar())

    # ------------------------------------------------------------------ campaigns

    def create_campaign(
        self,
        name: str,
        yaml_text: str,
        config_hash: str,
        software_version: str,
        *,
        source_dir: str | None = None,
        estimator_hash: str | None = None,
        lease_owner: str | None = None,
        lease_grace_s: float = leases.DEFAULT_GRACE_S,
    ) -> CampaignRecord:
        """A new campaign (status 'created'); CampaignExists if the name is taken.

        With ``lease_owner`` the campaign's lease is claimed in the same transaction (see
        ``claim_lease``), so no other process can run it between its creation and its start.
        """
        try:
            return self._create_campaign(
                name,
                yaml_text,
                config_hash,
                software_version,
                source_dir=source_dir,
                estimator_hash=estimator_hash,
                lease_owner=lease_owner,
                lease_grace_s=lease_grace_s,
            )
        except IntegrityError as exc:  # a concurrent creation won the unique name
            raise CampaignExists(f"name: a campaign called {name!r} already exists") from exc

    def _create_campaign(
        self,
        name: str,
        yaml_text: str,
        config_hash: str,
        software_version: str,
        *,
        source_dir: str | None,
        estimator_hash: str | None,
        lease_owner: str | None,
        lease_grace_s: float,
    ) -> CampaignRecord:
        now = utcnow()
        with self._writing() as s:
            if s.scalar(select(Campaign.id).where(Campaign.name == name)) is not None:
                raise CampaignExists(f"name: a campaign called {name!r} already exists")
            row = Campaign(
                name=name,
                yaml_text=yaml_text,
                config_hash=config_hash,
                software_version=software_version,
                status="created",
                created_at=now,
                updated_at=now,
            )
            s.add(row)
            s.flush()
            s.add(
                CampaignConfigVersion(
                    campaign_id=row.id,
                    yaml_text=yaml_text,
                    config_hash=config_hash,
                    software_version=software_version,
                    reason="created",
                    created_at=now,
                )
            )
            if self._has_leases:
                s.add(
                    CampaignProvenance(
                        campaign_id=row.id, source_dir=source_dir, estimator_hash=estimator_hash
                    )
                )
            s.flush()
            if lease_owner is not None:
                self._fence = leases.claim(s, row.id, lease_owner, lease_grace_s)
            return _campaign_record(row)

    def get_campaign(self, name: str) -> CampaignRecord | None:
        with self._reading() as s:
            row = s.scalar(select(Campaign).where(Campaign.name == name))
            return None if row is None else _campaign_record(row)

    def list_campaigns(self) -> list[CampaignRecord]:
        with self._reading() as s:
            rows = s.scalars(select(Campaign).order_by(Campaign.created_at, Campaign.id))
            return [_campaign_record(r) for r in rows]

    def campaign_summaries(self) -> list[dict[str, Any]]:
        """Per campaign: its record plus trial counts by status (one query)."""
        with self._reading() as s:
            counts: dict[int, dict[str, int]] = {}
            stmt = select(Trial.campaign_id, Trial.status, func.count()).group_by(
                Trial.campaign_id, Trial.status
            )
            for cid, status, n in s.execute(stmt):
                counts.setdefault(cid, {})[status] = n
            rows = s.scalars(select(Campaign).order_by(Campaign.created_at, Campaign.id))
            out = [{"campaign": _campaign_record(r), "counts": counts.get(r.id, {})} for r in rows]
            for summary in out:
                lease = None
                if self._has_leases:
                    lease = leases.info(s, summary["campaign"].id)
                summary["lease"] = None if lease is None else lease.state
                self._add_workers(s, summary)
            return out

    def _add_workers(self, s: Session, summary: dict[str, Any]) -> None:
        """The campaign's workers (revision 0003 on; store/worker_views.py)."""
        from orchestrator.store import worker_views, workers

        found = []
        if schema.reached(self.revision, schema.WORKERS_REVISION):
            found = [worker_views.worker_json(w) for w in workers.states(s, summary["campaign"].id)]
        summary["workers"] = found
        summary["lease"] = worker_views.campaign_liveness(summary["lease"], found)

    def set_campaign_status(self, campaign_id: int, status: str, reason: str | None = None) -> None:
        if status not in CAMPAIGN_STATUSES:
            raise ValueError(f"status: expected one of {CAMPAIGN_STATUSES}, got {status!r}")
        with self._writing() as s:
            row = self._campaign_row(s, campaign_id)
            row.status = status
            row.status_reason = reason
            row.updated_at = utcnow()

    def update_campaign_config(
        self,
        campaign_id: int,
        yaml_text: str,
        config_hash: str,
        software_version: str,
        reason: str = "extended",
    ) -> None:
        """Replace the campaign's YAML (after an allowed --extend), keeping the old in history."""
        with self._writing() as s:
            row = self._campaign_row(s, campaign_id)
            now = utcnow()
            row.yaml_text = yaml_text
            row.config_hash = config_hash
            row.updated_at = now
            s.add(
                CampaignConfigVersion(
                    campaign_id=campaign_id,
                    yaml_text=yaml_text,
                    config_hash=config_hash,
                    software_version=software_version,
                    reason=reason,
                    created_at=now,
                )
            )

    def config_history(self, campaign_id: int) -> list[dict[str, Any]]:
        with self._reading() as s:
            rows = s.scalars(
                select(CampaignConfigVersion)
                .where(CampaignConfigVersion.campaign_id == campaign_id)
                .order_by(CampaignConfigVersion.id)
            )
            return [
                {
                    "yaml_text": r.yaml_text,
                    "config_hash": r.config_hash,
                    "software_version": r.software_version,
                    "reason": r.reason,
                    "created_at": r.created_at,
                }
                for r in rows
            ]

    # ------------------------------------------------------------------ leases

    @property
    def _has_leases(self) -> bool:
        """Whether the schema has the lease and provenance tables (0002 or a later one)."""
        return schema.reached(self.revision, schema.LEASE_REVISION)

    @property
    def lease(self) -> leases.Lease | None:
        """The lease this store holds (and fences its writes with), if any."""
        return self._fence

    def claim_lease(
        self, campaign_id: int, owner: str, grace_s: float = leases.DEFAULT_GRACE_S
    ) -> leases.Lease:
        """Take the campaign's lease (leases.LeaseHeld if a live process holds it); from
        now on every write of this store checks it is still ours."""
        with self._writing(fenced=False) as s:
            self._campaign_row(s, campaign_id)
            lease = leases.claim(s, campaign_id, owner, grace_s)
        self._fence = lease
        return lease

    def renew_lease(self, lease: leases.Lease) -> bool:
        with self._writing(fenced=False) as s:
            return leases.renew(s, lease)

    def release_lease(self, lease: leases.Lease) -> None:
        self._fence = None
        with self._writing(fenced=False) as s:
            leases.release(s, lease)

    def lease_info(self, campaign_id: int) -> leases.LeaseInfo | None:
        """The campaign's lease as readers see it (None before revision 0002 or never run)."""
        if not self._has_leases:
            return None
        with self._reading() as s:
            return leases.info(s, campaign_id)

    # ------------------------------------------------------------------ provenance

    def provenance(self, campaign_id: int) -> tuple[str | None, str | None]:
        """(the campaign file's folder, the estimator hash it scores with); Nones if unknown."""
        if not self._has_leases:
            return None, None
        with self._reading() as s:
            row = s.get(CampaignProvenance, campaign_id)
            return (None, None) if row is None else (row.source_dir, row.estimator_hash)

    def record_estimator(
        self, campaign_id: int, estimator_hash: str, reason: str | None = None
    ) -> None:
        """Set the campaign's estimator hash; with ``reason`` (an allowed change) also add a
        line to its config history, so the change is on record."""
        with self._writing() as s:
            row = self._campaign_row(s, campaign_id)
            prov = s.get(CampaignProvenance, campaign_id)
            if prov is None:
                s.add(CampaignProvenance(campaign_id=campaign_id, estimator_hash=estimator_hash))
            else:
                prov.estimator_hash = estimator_hash
            if reason is not None:
                now = utcnow()
                row.updated_at = now
                s.add(
                    CampaignConfigVersion(
                        campaign_id=campaign_id,
                        yaml_text=row.yaml_text,
                        config_hash=row.config_hash,
                        software_version=row.software_version,
                        reason=reason[:200],
                        created_at=now,
                    )
                )

    @staticmethod
    def _campaign_row(s: Session, campaign_id: int) -> Campaign:
        row = s.get(Campaign, campaign_id)
        if row is None:
            raise ValueError(f"campaign_id: no campaign with id {campaign_id}")
        return row

    # ------------------------------------------------------------------ trials

    def begin_trial(
        self,
        campaign_id: int,
        index: int,
        setting_hz: float,
        amplitude_deg: float,
        ratio: float | None,
        proposal: Any = None,
        *,
        offset_deg: float = 0.0,
        attempt: int | None = None,
        status: str = "running",
    ) -> int:
        """Insert a trial (status 'running' by default) and return its id.

        ``attempt`` defaults to one more than the attempts already stored for this index,
        so re-running an interrupted or failed trial keeps its index. ``proposal`` is the
        optimiser's details (a mapping or a dataclass): its phase, acquisition value,
        posterior mean/std, over-exploitation retries, fit and generation seconds go to
        columns, the whole of it to ``proposal_json``.
        """
        if status not in ("proposed", "running"):
            raise ValueError(f"status: a new trial is 'proposed' or 'running', got {status!r}")
        for name, value in (("setting_hz", setting_hz), ("amplitude_deg", amplitude_deg)):
            if not math.isfinite(float(value)):
                raise ValueError(f"{name}: must be finite, got {value!r}")
        details = _as_dict(proposal)
        with self._writing() as s:
            self._campaign_row(s, campaign_id)
            if attempt is None:
                last = s.scalar(
                    select(func.max(Trial.attempt)).where(
                        Trial.campaign_id == campaign_id, Trial.index == index
                    )
                )
                attempt = (last or 0) + 1
            retries = _attr(details, "overexploit_retries")
            row = Trial(
                campaign_id=campaign_id,
                index=int(index),
                attempt=int(attempt),
                status=status,
                frequency_hz=float(setting_hz),
                amplitude_deg=float(amplitude_deg),
                ratio=_float(ratio),
                offset_deg=float(offset_deg),
                started_at=utcnow() if status == "running" else None,
                proposal_phase=_attr(details, "phase", "proposal_phase"),
                acquisition_value=_float(_attr(details, "acquisition_value")),
                posterior_mean=_float(_attr(details, "posterior_mean")),
                posterior_std=_float(_attr(details, "posterior_std")),
                overexploit_retries=None if retries is None else int(retries),
                fit_seconds=_float(_attr(details, "fit_seconds")),
                generation_seconds=_float(_attr(details, "generation_seconds")),
                proposal_json=dumps(details) if details else None,
            )
            s.add(row)
            s.flush()
            return row.id

    def finish_trial(
        self,
        trial_id: int,
        status: str,
        *,
        reason: str | None = None,
        recording: Any = None,
        shape: Any = None,
        scores: Any = None,
        truth: Any = None,
        objective: float | None = None,
        quality: Any = None,
        estimator_hash: str | None = None,
        duration_seconds: float | None = None,
        wall_seconds: float | None = None,
    ) -> None:
        """Close a trial: status, scores, truth, fault counts and all blobs in ONE transaction.

        ``recording`` (drivers.recording.Recording) is stored as ``recording.<field>`` blobs
        plus its metadata; its ``quality`` and ``truth`` are used when those arguments are
        None. ``shape`` (estimators.types.ShapeSeries) becomes ``shape.<field>`` blobs.
        ``truth`` may be a GroundTruth or a mapping with twi, tip_deflection_rad,
        thrust_mean_n. If anything fails, nothing of it is written.
        """
        if status not in FINAL_STATUSES:
            raise ValueError(f"status: expected one of {FINAL_STATUSES}, got {status!r}")
        if status == "completed" and objective is not None and not math.isfinite(objective):
            # Stored as NULL it would make a "completed" trial the campaign cannot resume from.
            raise ValueError(
                f"objective: a completed trial needs a finite value, got {objective!r}"
            )
        # Build everything before touching the session, then write it in one go.
        blobs: dict[str, NDArray[Any]] = {}
        values: dict[str, Any] = {}
        if recording is not None:
            arrays, meta = split_arrays(recording, "recording")
            blobs.update(arrays)
            quality = quality if quality is not None else meta.pop("quality", None)
            truth = truth if truth is not None else meta.pop("truth", None)
            meta.pop("quality", None)
            meta.pop("truth", None)
            values["recording_json"] = dumps(meta)
            if duration_seconds is None and arrays.get("recording.t_s") is not None:
                t = arrays["recording.t_s"]
                duration_seconds = float(t[-1] - t[0]) if t.size > 1 else 0.0
        if shape is not None:
            arrays, meta = split_arrays(shape, "shape")
            blobs.update(arrays)
            blobs["shape.meta"] = np.frombuffer(dumps(meta).encode(), dtype=np.uint8)
        if truth is not None:
            arrays, _meta = split_arrays(truth, "truth")
            blobs.update(arrays)
            values["truth_twi"] = _float(_attr(truth, "twi"))
            values["truth_tip_deflection_rad"] = _float(
                _attr(truth, "tip_deflection_rad", "tip_deflection")
            )
            values["truth_thrust_mean_n"] = _float(_attr(truth, "thrust_mean_n", "thrust_mean"))
        if scores is not None:
            values.update(_score_columns(scores))
            values["scores_json"] = _scalars_json(scores)
            score_arrays = {
                f"scores.{k}": v for k, v in _as_dict(scores).items() if isinstance(v, np.ndarray)
            }
            blobs.update(score_arrays)
        if quality is not None:
            for name in FAULT_FIELDS:
                v = _attr(quality, name)
                values[name] = None if v is None else int(v)
            values["servo_tracking_error_rad"] = _float(_attr(quality, "servo_tracking_error_rad"))
            valid = _attr(quality, "valid")
            values["quality_valid"] = None if valid is None else bool(valid)
            reasons = _attr(quality, "reasons")
            values["quality_reasons"] = None if reasons is None else dumps(list(reasons))
        encoded = {name: (arr, encode_npy(arr)) for name, arr in blobs.items()}
        with self._writing() as s:
            row = self._trial_row(s, trial_id)
            if row.status in FINAL_STATUSES:
                raise ValueError(
                    f"trial_id: trial {trial_id} is already closed ({row.status}); "
                    "begin a new attempt instead"
                )
            row.status = status
            row.reason = reason
            row.objective = _float(objective)
            row.estimator_hash = estimator_hash
            row.duration_seconds = _float(duration_seconds)
            row.finished_at = utcnow()
            if wall_seconds is None and row.started_at is not None:
                wall_seconds = (row.finished_at - row.started_at).total_seconds()
            row.wall_seconds = _float(wall_seconds)
            for name, value in values.items():
                setattr(row, name, value)
            for name, (arr, data) in encoded.items():
                s.add(
                    Blob(
                        trial_id=trial_id,
                        name=name,
                        dtype=arr.dtype.str,
                        shape=json.dumps(list(arr.shape)),
                        data=data,
                    )
                )

    def mark_trial(self, trial_id: int, status: str, reason: str) -> None:
        """Set a trial's status and reason (e.g. 'interrupted'), without results."""
        if status not in TRIAL_STATUSES:
            raise ValueError(f"status: expected one of {TRIAL_STATUSES}, got {status!r}")
        with self._writing() as s:
            row = self._trial_row(s, trial_id)
            row.status = status
            row.reason = reason
            if status in FINAL_STATUSES and row.finished_at is None:
                row.finished_at = utcnow()

    def settle_running(
        self, campaign_id: int, reason: str = "found running at start-up"
    ) -> list[int]:
        """Mark every 'running' or 'proposed' trial of a campaign interrupted; their ids."""
        with self._writing() as s:
            rows = s.scalars(
                select(Trial)
                .where(Trial.campaign_id == campaign_id, Trial.status.in_(("running", "proposed")))
                .order_by(Trial.index, Trial.attempt)
            ).all()
            now = utcnow()
            for row in rows:
                row.status = "interrupted"
                row.reason = reason
                row.finished_at = now
            return [row.id for row in rows]

    def trials(self, campaign_id: int) -> list[TrialRecord]:
        """All trials of a campaign, ordered by index then attempt."""
        with self._reading() as s:
            rows = s.scalars(
                select(Trial)
                .where(Trial.campaign_id == campaign_id)
                .order_by(Trial.index, Trial.attempt)
            )
            return [_trial_record(r) for r in rows]

    def trial(self, trial_id: int) -> TrialRecord | None:
        with self._reading() as s:
            row = s.get(Trial, trial_id)
            return None if row is None else _trial_record(row)

    def trial_by_index(
        self, campaign_id: int, index: int, attempt: int | None = None
    ) -> TrialRecord | None:
        """The trial at ``index`` (its last attempt unless ``attempt`` is given)."""
        with self._reading() as s:
            stmt = select(Trial).where(Trial.campaign_id == campaign_id, Trial.index == index)
            if attempt is not None:
                stmt = stmt.where(Trial.attempt == attempt)
            row = s.scalars(stmt.order_by(Trial.attempt.desc())).first()
            return None if row is None else _trial_record(row)

    @staticmethod
    def _trial_row(s: Session, trial_id: int) -> Trial:
        row = s.get(Trial, trial_id)
        if row is None:
            raise ValueError(f"trial_id: no trial with id {trial_id}")
        return row

    # ------------------------------------------------------------------ blobs

    def blobs(self, trial_id: int, prefix: str = "") -> dict[str, NDArray[Any]]:
        """The trial's arrays whose names start with ``prefix``, decoded (never unpickled)."""
        with self._reading() as s:
            stmt = select(Blob).where(Blob.trial_id == trial_id)
            if prefix:
                stmt = stmt.where(Blob.name.startswith(prefix, autoescape=True))
            return {b.name: decode_npy(b.data) for b in s.scalars(stmt.order_by(Blob.name))}

    def load_recording(self, trial_id: int) -> Any:
        """Rebuild the trial's drivers.recording.Recording from its blobs (None if absent)."""
        from drivers.recording import Recording, RecordingQuality
        from drivers.waveform import Waveform

        record = self.trial(trial_id)
        arrays = self.blobs(trial_id, "recording.")
        if record is None or not arrays:
            return None
        meta = dict(record.recording_meta or {})
        wave = meta.pop("waveform", None) or {}
        fields = {k.removeprefix("recording."): v for k, v in arrays.items()}
        known = {f.name for f in dataclasses.fields(Recording)}
        extra = {k: v for k, v in meta.items() if k in known}
        if "channels" in extra:
            extra["channels"] = tuple(extra["channels"])
        quality = RecordingQuality(
            **{
                name: getattr(record, name)
                for name in FAULT_FIELDS
                if getattr(record, name) is not None
            },
            servo_tracking_error_rad=record.servo_tracking_error_rad or 0.0,
            valid=True if record.quality_valid is None else record.quality_valid,
            reasons=tuple(record.quality_reasons or ()),
        )
        return Recording(
            **{k: v for k, v in fields.items() if k in known},
            waveform=Waveform(**wave),
            quality=quality,
            **extra,
        )

    # ------------------------------------------------------------------ rescores

    def add_rescore(
        self,
        trial_id: int,
        estimator_hash: str,
        estimator_name: str,
        *,
        scores: Any,
        objective: float | None = None,
        shape: Any = None,
    ) -> int:
        """Store scores from another estimator beside the trial's originals (never over them).

        Re-scoring with the same estimator replaces that estimator's earlier rescore only.
        """
        blobs: dict[str, NDArray[Any]] = {}
        prefix = f"rescore.{estimator_hash[:16]}"
        if shape is not None:
            arrays, _meta = split_arrays(shape, f"{prefix}.shape")
            blobs.update(arrays)
        encoded = {name: (arr, encode_npy(arr)) for name, arr in blobs.items()}
        cols = _score_columns(scores)
        with self._writing() as s:
            self._trial_row(s, trial_id)
            old = s.scalar(
                select(Rescore).where(
                    Rescore.trial_id == trial_id, Rescore.estimator_hash == estimator_hash
                )
            )
            if old is not None:
                s.delete(old)
                for b in s.scalars(
                    select(Blob).where(
                        Blob.trial_id == trial_id, Blob.name.startswith(prefix + ".")
                    )
                ):
                    s.delete(b)
                s.flush()
            row = Rescore(
                trial_id=trial_id,
                estimator_hash=estimator_hash,
                estimator_name=estimator_name,
                objective=_float(objective),
                scores_json=_scalars_json(scores),
                created_at=utcnow(),
                **cols,
            )
            s.add(row)
            for name, (arr, data) in encoded.items():
                s.add(
                    Blob(
                        trial_id=trial_id,
                        name=name,
                        dtype=arr.dtype.str,
                        shape=json.dumps(list(arr.shape)),
                        data=data,
                    )
                )
            s.flush()
            return row.id

    def rescores(
        self, campaign_id: int, trial_ids: Sequence[int] | None = None
    ) -> list[RescoreRecord]:
        with self._reading() as s:
            stmt = select(Rescore).join(Trial).where(Trial.campaign_id == campaign_id)
            if trial_ids is not None:
                stmt = stmt.where(Rescore.trial_id.in_(list(trial_ids)))
            rows = s.scalars(stmt.order_by(Rescore.trial_id, Rescore.id))
            return [_rescore_record(r) for r in rows]


__all__ = [
    "CampaignRecord",
    "RescoreRecord",
    "Store",
    "StoreError",
    "TrialRecord",
    "jsonable",
    "utcnow",
]
