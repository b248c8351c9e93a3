"""SQLAlchemy 2 ORM models of the results database (see docs/schema.md).

What people query (campaign, trial index, status, setting, scores, times, proposal details,
fault counts) lives in typed columns; raw streams live in ``blobs`` as ``.npy`` bytes. The
alembic migrations in ``orchestrator/migrations`` create these tables; a test checks that the
models and the migrations agree.
"""

from __future__ import annotations

import datetime as dt

from sqlalchemy import (
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Integer,
    LargeBinary,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

# Trial and campaign states (Ax/Optuna) as their stored strings, re-exported from
# trial_state.py (their one home; they were spelled here before).
from orchestrator.trial_state import CAMPAIGN_STATUSES as CAMPAIGN_STATUSES
from orchestrator.trial_state import FINAL_STATUSES as FINAL_STATUSES
from orchestrator.trial_state import TRIAL_STATUSES as TRIAL_STATUSES


class Base(DeclarativeBase):
    pass


class Campaign(Base):
    __tablename__ = "campaigns"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(200), unique=True, nullable=False)
    yaml_text: Mapped[str] = mapped_column(Text, nullable=False)  # the exact file as given
    config_hash: Mapped[str] = mapped_column(String(64), nullable=False)
    software_version: Mapped[str] = mapped_column(String(64), nullable=False)
    status: Mapped[str] = mapped_column(String(20), nullable=False, default="created")
    status_reason: Mapped[str | None] = mapped_column(Text)
    created_at: Mapped[dt.datetime] = mapped_column(DateTime, nullable=False)
    updated_at: Mapped[dt.datetime] = mapped_column(DateTime, nullable=False)

    trials: Mapped[list[Trial]] = relationship(back_populates="campaign")


class CampaignConfigVersion(Base):
    """Every campaign file a campaign ran under (the first, then each --extend)."""

    __tablename__ = "campaign_configs"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    campaign_id: Mapped[int] = mapped_column(
        ForeignKey("campaigns.id", ondelete="CASCADE"), nullable=False, index=True
    )
    yaml_text: Mapped[str] = mapped_column(Text, nullable=False)
    config_hash: Mapped[str] = mapped_column(String(64), nullable=False)
    software_version: Mapped[str] = mapped_column(String(64), nullable=False)
    reason: Mapped[str] = mapped_column(String(200), nullable=False)
    created_at: Mapped[dt.datetime] = mapped_column(DateTime, nullable=False)


class Trial(Base):
    __tablename__ = "trials"
    __table_args__ = (UniqueConstraint("campaign_id", "index", "attempt", name="uq_trial_attempt"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    campaign_id: Mapped[int] = mapped_column(
        ForeignKey("campaigns.id", ondelete="CASCADE"), nullable=False, index=True
    )
    index: Mapped[int] = mapped_column(Integer, nullable=False)
    attempt: Mapped[int] = mapped_column(Integer, nullable=False, default=1)
    status: Mapped[str] = mapped_column(String(20), nullable=False, index=True)
    reason: Mapped[str | None] = mapped_column(Text)

    # The setting.
    frequency_hz: Mapped[float] = mapped_column(Float, nullable=False)
    amplitude_deg: Mapped[float] = mapped_column(Float, nullable=False)
    ratio: Mapped[float | None] = mapped_column(Float)  # f / f0
    offset_deg: Mapped[float] = mapped_column(Float, nullable=False, default=0.0)

    # Scores from the estimated shape (and the load cell).
    objective: Mapped[float | None] = mapped_column(Float)
    twi: Mapped[float | None] = mapped_column(Float)
    tip_deflection_rad: Mapped[float | None] = mapped_column(Float)
    thrust_mean_n: Mapped[float | None] = mapped_column(Float)
    thrust_std_n: Mapped[float | None] = mapped_column(Float)
    # The free robot's speed from the position channel (revision 0006; deferred, so a
    # database of an older revision is still read: reads undefer it from 0006 on).
    swim_speed_m_s: Mapped[float | None] = mapped_column(
        Float, deferred=True, deferred_group="swim"
    )
    scores_json: Mapped[str | None] = mapped_column(Text)
    # The twin's true metrics (null on hardware).
    truth_twi: Mapped[float | None] = mapped_column(Float)
    truth_tip_deflection_rad: Mapped[float | None] = mapped_column(Float)
    truth_thrust_mean_n: Mapped[float | None] = mapped_column(Float)

    # Times: host UTC instants, device seconds for the trial's physical duration.
    started_at: Mapped[dt.datetime | None] = mapped_column(DateTime)
    finished_at: Mapped[dt.datetime | None] = mapped_column(DateTime)
    duration_seconds: Mapped[float | None] = mapped_column(Float)
    wall_seconds: Mapped[float | None] = mapped_column(Float)

    # How the optimiser chose the setting.
    proposal_phase: Mapped[str | None] = mapped_column(String(40))
    acquisition_value: Mapped[float | None] = mapped_column(Float)
    posterior_mean: Mapped[float | None] = mapped_column(Float)
    posterior_std: Mapped[float | None] = mapped_column(Float)
    overexploit_retries: Mapped[int | None] = mapped_column(Integer)
    fit_seconds: Mapped[float | None] = mapped_column(Float)
    generation_seconds: Mapped[float | None] = mapped_column(Float)
    proposal_json: Mapped[str | None] = mapped_column(Text)

    # Provenance and rig health.
    estimator_hash: Mapped[str | None] = mapped_column(String(64))
    recording_json: Mapped[str | None] = mapped_column(Text)  # rate, waveform, length, source
    frames_expected: Mapped[int | None] = mapped_column(Integer)
    frames_received: Mapped[int | None] = mapped_column(Integer)
    frames_dropped: Mapped[int | None] = mapped_column(Integer)
    crc_errors: Mapped[int | None] = mapped_column(Integer)
    resyncs: Mapped[int | None] = mapped_column(Integer)
    stalls: Mapped[int | None] = mapped_column(Integer)
    reconnects: Mapped[int | None] = mapped_column(Integer)
    servo_tracking_error_rad: Mapped[float | None] = mapped_column(Float)
    quality_valid: Mapped[bool | None] = mapped_column(Boolean)
    quality_reasons: Mapped[str | None] = mapped_column(Text)  # JSON list

    campaign: Mapped[Campaign] = relationship(back_populates="trials")
    blobs: Mapped[list[Blob]] = relationship(back_populates="trial", cascade="all, delete-orphan")


class Blob(Base):
    """One numpy array of a trial as ``.npy`` bytes (np.save(allow_pickle=False))."""

    __tablename__ = "blobs"
    __table_args__ = (UniqueConstraint("trial_id", "name", name="uq_blob_name"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    trial_id: Mapped[int] = mapped_column(
        ForeignKey("trials.id", ondelete="CASCADE"), nullable=False, index=True
    )
    name: Mapped[str] = mapped_column(String(200), nullable=False)  # e.g. "recording.t_s"
    dtype: Mapped[str] = mapped_column(String(40), nullable=False)
    shape: Mapped[str] = mapped_column(String(200), nullable=False)  # JSON list
    data: Mapped[bytes] = mapped_column(LargeBinary, nullable=False)

    trial: Mapped[Trial] = relationship(back_populates="blobs")


class Rescore(Base):
    """Scores recomputed with another estimator, kept beside the trial's original scores."""

    __tablename__ = "rescores"
    __table_args__ = (UniqueConstraint("trial_id", "estimator_hash", name="uq_rescore"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    trial_id: Mapped[int] = mapped_column(
        ForeignKey("trials.id", ondelete="CASCADE"), nullable=False, index=True
    )
    estimator_hash: Mapped[str] = mapped_column(String(64), nullable=False)
    estimator_name: Mapped[str] = mapped_column(Text, nullable=False)
    objective: Mapped[float | None] = mapped_column(Float)
    twi: Mapped[float | None] = mapped_column(Float)
    tip_deflection_rad: Mapped[float | None] = mapped_column(Float)
    thrust_mean_n: Mapped[float | None] = mapped_column(Float)
    thrust_std_n: Mapped[float | None] = mapped_column(Float)
    scores_json: Mapped[str | None] = mapped_column(Text)
    created_at: Mapped[dt.datetime] = mapped_column(DateTime, nullable=False)


class CampaignLease(Base):
    """Who may write a campaign now: one running process, renewed by its heartbeat.

    A lease is *held* while ``released_at`` is null and ``expires_at`` lies ahead; each
    take-over increments ``token``, and every write of the holder checks it (fencing), so a
    process that lost its lease cannot write over its successor. ``scope`` names what is
    leased: ``"campaign"`` today; several workers on one campaign (issue 18) can lease
    narrower scopes (a trial slot) in the same table.
    """

    __tablename__ = "campaign_leases"
    __table_args__ = (UniqueConstraint("campaign_id", "scope", name="uq_lease_scope"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    campaign_id: Mapped[int] = mapped_column(
        ForeignKey("campaigns.id", ondelete="CASCADE"), nullable=False, index=True
    )
    scope: Mapped[str] = mapped_column(String(200), nullable=False)
    owner: Mapped[str] = mapped_column(Text, nullable=False)  # "host:pid:random"
    host: Mapped[str] = mapped_column(String(255), nullable=False)
    pid: Mapped[int] = mapped_column(Integer, nullable=False)
    token: Mapped[int] = mapped_column(Integer, nullable=False)
    grace_seconds: Mapped[float] = mapped_column(Float, nullable=False)
    acquired_at: Mapped[dt.datetime] = mapped_column(DateTime, nullable=False)
    heartbeat_at: Mapped[dt.datetime] = mapped_column(DateTime, nullable=False)
    expires_at: Mapped[dt.datetime] = mapped_column(DateTime, nullable=False)
    released_at: Mapped[dt.datetime | None] = mapped_column(DateTime)


class CampaignProvenance(Base):
    """Where a campaign's relative paths point, and which estimator it scores with.

    A table of its own (not new columns on ``campaigns``) so that read-only commands can
    still read a database at the previous revision without upgrading it.
    """

    __tablename__ = "campaign_provenance"

    campaign_id: Mapped[int] = mapped_column(
        ForeignKey("campaigns.id", ondelete="CASCADE"), primary_key=True
    )
    source_dir: Mapped[str | None] = mapped_column(Text)  # the campaign file's folder, absolute
    estimator_hash: Mapped[str | None] = mapped_column(String(64))


class CampaignWorker(Base):
    """One worker (a process driving one rig) that has joined a campaign (docs/multi-rig.md).

    Its heartbeat keeps ``expires_at`` ahead while it runs; ``results list`` shows it. The
    rig's identity (IDENTIFY), calibration and estimator are recorded as the worker found them;
    each trial's own copy is in :class:`TrialLease`.
    """

    __tablename__ = "campaign_workers"
    __table_args__ = (UniqueConstraint("campaign_id", "name", name="uq_worker_name"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    campaign_id: Mapped[int] = mapped_column(
        ForeignKey("campaigns.id", ondelete="CASCADE"), nullable=False, index=True
    )
    name: Mapped[str] = mapped_column(String(200), nullable=False)  # default host:port
    host: Mapped[str] = mapped_column(String(255), nullable=False)
    pid: Mapped[int] = mapped_column(Integer, nullable=False)
    token: Mapped[int] = mapped_column(Integer, nullable=False)
    rig: Mapped[str | None] = mapped_column(Text)  # the port it drives
    rig_identity: Mapped[str | None] = mapped_column(Text)
    calibration_json: Mapped[str | None] = mapped_column(Text)
    estimator_hash: Mapped[str | None] = mapped_column(String(64))
    grace_seconds: Mapped[float] = mapped_column(Float, nullable=False)
    started_at: Mapped[dt.datetime] = mapped_column(DateTime, nullable=False)
    heartbeat_at: Mapped[dt.datetime] = mapped_column(DateTime, nullable=False)
    expires_at: Mapped[dt.datetime] = mapped_column(DateTime, nullable=False)
    stopped_at: Mapped[dt.datetime | None] = mapped_column(DateTime)


class TrialLease(Base):
    """Who runs a trial now, and with what: the per-trial lease of several workers.

    Created with the trial row, in the claim's transaction (store/claims.py). The worker
    renews ``expires_at``; every write it makes to the trial checks ``token`` (fencing). A
    worker that stops renewing loses the trial: another settles it as interrupted (bumping the
    token, setting ``released_at``) and re-runs the slot.
    """

    __tablename__ = "trial_leases"

    trial_id: Mapped[int] = mapped_column(
        ForeignKey("trials.id", ondelete="CASCADE"), primary_key=True
    )
    campaign_id: Mapped[int] = mapped_column(
        ForeignKey("campaigns.id", ondelete="CASCADE"), nullable=False, index=True
    )
    worker: Mapped[str] = mapped_column(String(200), nullable=False)
    host: Mapped[str] = mapped_column(String(255), nullable=False)
    pid: Mapped[int] = mapped_column(Integer, nullable=False)
    token: Mapped[int] = mapped_column(Integer, nullable=False)
    grace_seconds: Mapped[float] = mapped_column(Float, nullable=False)
    acquired_at: Mapped[dt.datetime] = mapped_column(DateTime, nullable=False)
    heartbeat_at: Mapped[dt.datetime] = mapped_column(DateTime, nullable=False)
    expires_at: Mapped[dt.datetime] = mapped_column(DateTime, nullable=False)
    released_at: Mapped[dt.datetime | None] = mapped_column(DateTime)
    rig: Mapped[str | None] = mapped_column(Text)
    rig_identity: Mapped[str | None] = mapped_column(Text)
    calibration_json: Mapped[str | None] = mapped_column(Text)
    estimator_hash: Mapped[str | None] = mapped_column(String(64))


class AuditEntry(Base):
    """One recorded change to a campaign's data: when (UTC), who (OS user, host), what.

    Written only by ``orchestrator.store.audit.record``. Exclusions and notes are read back
    from here (the last exclude/include of a trial decides), so the log is the one record.
    """

    __tablename__ = "audit_log"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    campaign_id: Mapped[int] = mapped_column(
        ForeignKey("campaigns.id", ondelete="CASCADE"), nullable=False, index=True
    )
    at: Mapped[dt.datetime] = mapped_column(DateTime, nullable=False)
    user: Mapped[str] = mapped_column(String(200), nullable=False)
    host: Mapped[str] = mapped_column(String(255), nullable=False)
    action: Mapped[str] = mapped_column(String(40), nullable=False)
    trial_index: Mapped[int | None] = mapped_column(Integer)
    detail: Mapped[str] = mapped_column(Text, nullable=False, default="")


class QueuedSetting(Base):
    """A setting a researcher enqueued (``tentacle enqueue``): run before the next proposal.

    Taken by the trial that runs it (``trial_id``, ``taken_at``) in the transaction that
    inserts that trial, so two rigs never take the same one and a resumed campaign finds
    the queue as the uninterrupted one did (store/researcher_queue.py).
    """

    __tablename__ = "queued_settings"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    campaign_id: Mapped[int] = mapped_column(
        ForeignKey("campaigns.id", ondelete="CASCADE"), nullable=False, index=True
    )
    frequency_hz: Mapped[float] = mapped_column(Float, nullable=False)
    amplitude_deg: Mapped[float] = mapped_column(Float, nullable=False)
    note: Mapped[str | None] = mapped_column(Text)
    enqueued_at: Mapped[dt.datetime] = mapped_column(DateTime, nullable=False)
    enqueued_by: Mapped[str] = mapped_column(String(255), nullable=False)  # user@host
    trial_id: Mapped[int | None] = mapped_column(ForeignKey("trials.id", ondelete="SET NULL"))
    taken_at: Mapped[dt.datetime | None] = mapped_column(DateTime)


class TrialApproval(Base):
    """A proposal waiting for (or given) a researcher's approval (``optimiser.approve``).

    One row per attempt that asked; ``state`` is ``approval_state.ApprovalState``'s value.
    """

    __tablename__ = "trial_approvals"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    campaign_id: Mapped[int] = mapped_column(
        ForeignKey("campaigns.id", ondelete="CASCADE"), nullable=False, index=True
    )
    trial_id: Mapped[int] = mapped_column(
        ForeignKey("trials.id", ondelete="CASCADE"), nullable=False, unique=True
    )
    index: Mapped[int] = mapped_column(Integer, nullable=False)
    frequency_hz: Mapped[float] = mapped_column(Float, nullable=False)
    amplitude_deg: Mapped[float] = mapped_column(Float, nullable=False)
    worker: Mapped[str | None] = mapped_column(String(200))
    state: Mapped[str] = mapped_column(String(16), nullable=False)
    reason: Mapped[str | None] = mapped_column(Text)
    requested_at: Mapped[dt.datetime] = mapped_column(DateTime, nullable=False)
    decided_at: Mapped[dt.datetime | None] = mapped_column(DateTime)
    decided_by: Mapped[str | None] = mapped_column(String(255))
