"""The workers that joined a campaign: joining, the heartbeat, leaving, and who is alive.

A worker is one process driving one rig (``tentacle run FILE --worker NAME``). Its row in
``campaign_workers`` says which rig it drives (port, IDENTIFY, calibration, estimator) and
carries a heartbeat; two live processes may not share a name (each rig's computer names
its own worker, by default host:port), and a single-process run is refused while live
workers are on the campaign (and the other way round, see claims.py).
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import json
import os
from typing import TYPE_CHECKING

from sqlalchemy import select, update

from orchestrator.store.claims import WorkerInfo
from orchestrator.store.leases import LeaseHeld
from orchestrator.store.liveness import HELD, RELEASED, lease_state, this_host
from orchestrator.store.models import CampaignWorker, Trial, TrialLease
from orchestrator.trial_state import TrialStatus

if TYPE_CHECKING:
    from sqlalchemy.orm import Session


def _now() -> dt.datetime:
    return dt.datetime.now(dt.UTC).replace(tzinfo=None)


@dataclasses.dataclass(frozen=True)
class Membership:
    """This process's place among a campaign's workers (renewed by its heartbeat)."""

    id: int
    campaign_id: int
    name: str
    token: int
    grace_seconds: float


@dataclasses.dataclass(frozen=True)
class WorkerState:
    """A worker as ``results list`` shows it."""

    name: str
    host: str
    pid: int
    rig: str | None
    rig_identity: str | None
    heartbeat_at: dt.datetime
    state: str  # held (alive), stale (stopped renewing, or its process is gone), released
    running_index: int | None  # the slot it runs now, if any


def _state(row: CampaignWorker, now: dt.datetime) -> str:
    return lease_state(row.host, row.pid, row.expires_at, row.stopped_at, now)


def join(s: Session, campaign_id: int, info: WorkerInfo) -> Membership:
    """Register (or re-register, after a restart) this process as worker ``info.name``."""
    now = _now()
    expires = now + dt.timedelta(seconds=info.grace_seconds)
    values = {
        "host": this_host(),
        "pid": os.getpid(),
        "rig": info.rig,
        "rig_identity": info.rig_identity,
        "calibration_json": None if info.calibration is None else json.dumps(info.calibration),
        "estimator_hash": info.estimator_hash,
        "grace_seconds": info.grace_seconds,
        "started_at": now,
        "heartbeat_at": now,
        "expires_at": expires,
        "stopped_at": None,
    }
    row = s.scalar(
        select(CampaignWorker)
        .where(CampaignWorker.campaign_id == campaign_id, CampaignWorker.name == info.name)
        .with_for_update()
    )
    if row is None:
        row = CampaignWorker(campaign_id=campaign_id, name=info.name, token=1, **values)
        s.add(row)
        s.flush()
        return Membership(row.id, campaign_id, info.name, 1, info.grace_seconds)
    if _state(row, now) == HELD:
        raise LeaseHeld(
            f"a worker called {info.name!r} is running already (process {row.pid} on "
            f"{row.host}); give each rig's worker its own name with --worker"
        )
    token = row.token + 1
    s.execute(
        update(CampaignWorker)
        .where(CampaignWorker.id == row.id, CampaignWorker.token == row.token)
        .values(token=token, **values)
        .execution_options(synchronize_session=False)
    )
    return Membership(row.id, campaign_id, info.name, token, info.grace_seconds)


def renew(s: Session, member: Membership) -> bool:
    now = _now()
    done = s.execute(
        update(CampaignWorker)
        .where(CampaignWorker.id == member.id, CampaignWorker.token == member.token)
        .values(heartbeat_at=now, expires_at=now + dt.timedelta(seconds=member.grace_seconds))
        .execution_options(synchronize_session=False)
    )
    return bool(done.rowcount == 1)  # type: ignore[attr-defined]


def leave(s: Session, member: Membership) -> None:
    now = _now()
    s.execute(
        update(CampaignWorker)
        .where(CampaignWorker.id == member.id, CampaignWorker.token == member.token)
        .values(stopped_at=now, expires_at=now)
        .execution_options(synchronize_session=False)
    )


def live_workers(s: Session, campaign_id: int) -> list[str]:
    """Names of the workers on the campaign that are alive now."""
    now = _now()
    rows = s.scalars(select(CampaignWorker).where(CampaignWorker.campaign_id == campaign_id))
    return [r.name for r in rows if _state(r, now) == HELD]


def refuse_live_workers(s: Session, campaign_id: int) -> None:
    """A single-process run may not start while workers share the campaign."""
    alive = live_workers(s, campaign_id)
    if alive:
        raise LeaseHeld(
            f"it is being run by {len(alive)} worker(s) ({', '.join(sorted(alive))}); "
            "join them with --worker NAME, or stop them first"
        )


def states(s: Session, campaign_id: int) -> list[WorkerState]:
    """Every worker that ever joined the campaign, by name."""
    now = _now()
    running: dict[str, int] = {}
    for worker, index in s.execute(
        select(TrialLease.worker, Trial.index)
        .join(Trial, Trial.id == TrialLease.trial_id)
        .where(
            TrialLease.campaign_id == campaign_id,
            TrialLease.released_at.is_(None),
            Trial.status == TrialStatus.RUNNING,
        )
    ):
        running[worker] = index
    out = []
    rows = s.scalars(
        select(CampaignWorker)
        .where(CampaignWorker.campaign_id == campaign_id)
        .order_by(CampaignWorker.name)
    )
    for r in rows:
        state = _state(r, now)
        out.append(
            WorkerState(
                r.name,
                r.host,
                r.pid,
                r.rig,
                r.rig_identity,
                r.heartbeat_at,
                state,
                None if state == RELEASED else running.get(r.name),
            )
        )
    return out
