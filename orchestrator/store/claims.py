"""Claiming work when several workers run one campaign: one lock, one trial, one lease.

A worker asks for its next trial with :func:`claim_trial`:

1. every running trial whose lease went stale (no heartbeat for its grace period, or its
   process gone from this host) is settled as ``interrupted`` and its lease revoked (under
   the lock below, and only when a read sees one);
2. the caller's ``choose`` looks at a snapshot of the trials and the settings still running
   and says what to run (a slot to re-run, or a new slot with its proposal) or why nothing
   can start (budget reached, as many running as allowed, nothing left to propose). It runs
   outside any lock: a proposal takes seconds, and the other workers must not wait for it;
3. in ONE write transaction the campaign row is locked (``SELECT ... FOR UPDATE`` on
   PostgreSQL; SQLite's ``BEGIN IMMEDIATE``, which the Store always uses for writes, already
   lets one writer in at a time), the snapshot is checked to be current (no trial row added,
   none settled since), and the trial row and its lease are inserted. A stale snapshot
   sends the claim back to 1; after a few tries the decision is made under the lock.

Because the decision is inserted only if nothing it was made from changed, two workers
never get the same slot, the budget is never overrun, and each proposal sees every trial
claimed before it as pending. The lease's ``token`` fences the trial: :class:`TrialFence` is checked
in every write the worker's Store makes, so a worker that lost its lease (stopped, cut off,
taken for dead) cannot write over the re-run.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import json
import os
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

from sqlalchemy import func, select, update

from orchestrator.store.leases import LeaseHeld, LeaseLost, release_row, renew_row
from orchestrator.store.liveness import HELD, STALE, lease_state, this_host
from orchestrator.store.models import Campaign, CampaignLease, Trial, TrialLease
from orchestrator.store.researcher import take_queued
from orchestrator.store.trial_columns import new_trial_row
from orchestrator.store.trial_status import write_status
from orchestrator.trial_state import OPEN_STATUSES, TrialStatus

if TYPE_CHECKING:
    from sqlalchemy.orm import Session

    from orchestrator.store.records import TrialRecord
    from orchestrator.store.sessions import StoreBase

DEFAULT_TRIAL_GRACE_S = 60.0


def _now() -> dt.datetime:
    return dt.datetime.now(dt.UTC).replace(tzinfo=None)


@dataclasses.dataclass(frozen=True)
class WorkerInfo:
    """A worker as it records itself: its name and what its rig is."""

    name: str
    rig: str | None = None
    rig_identity: str | None = None
    calibration: dict[str, Any] | None = None
    estimator_hash: str | None = None
    grace_seconds: float = DEFAULT_TRIAL_GRACE_S


@dataclasses.dataclass(frozen=True)
class NewTrial:
    """What ``choose`` asks to start: a slot, its setting and the proposal (a JSON dict)."""

    index: int
    frequency_hz: float
    amplitude_deg: float
    ratio: float | None
    offset_deg: float
    proposal: dict[str, Any]
    status: TrialStatus = TrialStatus.RUNNING  # proposed: it waits for an approval first


@dataclasses.dataclass(frozen=True)
class NoTrial:
    """Why nothing starts now; ``final`` when nothing ever will (the campaign is done)."""

    reason: str
    final: bool


@dataclasses.dataclass(frozen=True)
class Claim:
    """A trial this worker now runs, and the lease token that fences its writes."""

    trial_id: int
    campaign_id: int
    index: int
    attempt: int
    token: int
    worker: str
    grace_seconds: float
    proposal: dict[str, Any]
    settled: tuple[int, ...] = ()  # stale trials this claim settled as interrupted


Choose = Callable[["Sequence[TrialRecord]", "Sequence[TrialRecord]"], "NewTrial | NoTrial"]


# ------------------------------------------------------------------------ the claim

# How many times a claim proposes outside the lock before it proposes under it: a proposal
# is redone only when another worker inserted a trial (or a stale one was settled) while it
# was being computed, which with trials minutes long and proposals seconds long is rare.
OPTIMISTIC_TRIES = 3


def claim_trial(
    store: StoreBase, campaign_id: int, worker: WorkerInfo, choose: Choose
) -> Claim | NoTrial:
    """Settle stale trials, then start what ``choose(trials, running)`` picks, atomically.

    ``trials`` are all attempts (index, attempt order) with the stale ones already settled;
    ``running`` the attempts still running (the pending settings a proposal must know).

    ``choose`` (the proposal: a GP fit and an acquisition search, seconds) runs outside the
    campaign lock on a snapshot of the trials; the lock is then held only to check that no
    trial row was added and none settled since the snapshot, and to insert the new trial.
    A changed snapshot means the decision may not be what it would be now (a slot taken,
    a setting now pending), so it is made again; after ``OPTIMISTIC_TRIES`` it is made
    under the lock, as a single transaction always could. Status changes of running trials
    (one completing, one failing) add no row: the decision saw them as pending and its
    ``computed_from`` says so, so it stays exact for the audit and within the budget.
    """
    settled: list[int] = []
    for _ in range(OPTIMISTIC_TRIES):
        settled += _settle_stale_now(store, campaign_id, worker)
        trials, mark = _snapshot(store, campaign_id)
        decision = choose(trials, [t for t in trials if t.status in OPEN_STATUSES])
        if isinstance(decision, NoTrial):
            return decision
        with store.writing() as s:
            _lock_campaign(s, campaign_id)
            now_settled = settle_stale(s, campaign_id, f"worker {worker.name} found it stale")
            if not now_settled and _mark(s, campaign_id) == mark:
                return _insert(s, campaign_id, worker, decision, trials, tuple(settled))
            settled += now_settled
    with store.writing() as s:  # many workers racing: decide under the lock
        _lock_campaign(s, campaign_id)
        settled += settle_stale(s, campaign_id, f"worker {worker.name} found it stale")
        trials = _read_trials(s, campaign_id)
        decision = choose(trials, [t for t in trials if t.status in OPEN_STATUSES])
        if isinstance(decision, NoTrial):
            return decision
        return _insert(s, campaign_id, worker, decision, trials, tuple(settled))


def _lock_campaign(s: Session, campaign_id: int) -> None:
    """Serialise claims on the campaign (a no-op lock on SQLite: BEGIN IMMEDIATE already is)."""
    s.execute(select(Campaign.id).where(Campaign.id == campaign_id).with_for_update())
    _refuse_single_runner(s, campaign_id)


def _settle_stale_now(store: StoreBase, campaign_id: int, worker: WorkerInfo) -> list[int]:
    """Settle stale trials under the lock, if a read sees any (most claims see none)."""
    with store.reading() as s:
        if not stale_trial_ids(s, campaign_id):
            return []
    with store.writing() as s:
        _lock_campaign(s, campaign_id)
        return settle_stale(s, campaign_id, f"worker {worker.name} found it stale")


def _mark(s: Session, campaign_id: int) -> tuple[int, int | None]:
    """What changes whenever a trial row is inserted: the row count and the largest id."""
    row = s.execute(
        select(func.count(Trial.id), func.max(Trial.id)).where(Trial.campaign_id == campaign_id)
    ).one()
    return int(row[0]), row[1]


def _read_trials(s: Session, campaign_id: int) -> list[TrialRecord]:
    from orchestrator.store.reads import campaign_trials

    return campaign_trials(s, campaign_id)  # each with its worker (cross-checks, the rig input)


def _snapshot(
    store: StoreBase, campaign_id: int
) -> tuple[list[TrialRecord], tuple[int, int | None]]:
    """Every attempt of the campaign and their mark. The mark is taken from the rows read,
    not by a second query: under PostgreSQL's READ COMMITTED each statement sees its own
    snapshot, and a claim committed between two statements would slip through."""
    with store.reading() as s:
        _refuse_single_runner(s, campaign_id)
        trials = _read_trials(s, campaign_id)
    return trials, (len(trials), max((t.id for t in trials), default=None))


def _insert(
    s: Session,
    campaign_id: int,
    worker: WorkerInfo,
    decision: NewTrial,
    trials: Sequence[TrialRecord],
    settled: tuple[int, ...],
) -> Claim:
    """The trial row and its lease, in the claim's write transaction."""
    attempt = 1 + max((t.attempt for t in trials if t.index == decision.index), default=0)
    d = decision
    row = new_trial_row(
        campaign_id,
        d.index,
        attempt,
        d.frequency_hz,
        d.amplitude_deg,
        d.ratio,
        d.offset_deg,
        d.proposal,
        _now() if d.status is TrialStatus.RUNNING else None,  # proposed: started when approved
    )
    write_status(s, row, decision.status)
    s.add(row)
    s.flush()
    take_queued(s, decision.proposal, row.id)  # an enqueued setting: taken by this claim
    now = _now()
    s.add(
        TrialLease(
            trial_id=row.id,
            campaign_id=campaign_id,
            worker=worker.name,
            host=this_host(),
            pid=os.getpid(),
            token=1,
            grace_seconds=worker.grace_seconds,
            acquired_at=now,
            heartbeat_at=now,
            expires_at=now + dt.timedelta(seconds=worker.grace_seconds),
            rig=worker.rig,
            rig_identity=worker.rig_identity,
            calibration_json=None if worker.calibration is None else json.dumps(worker.calibration),
            estimator_hash=worker.estimator_hash,
        )
    )
    s.flush()
    return Claim(
        row.id,
        campaign_id,
        decision.index,
        attempt,
        1,
        worker.name,
        worker.grace_seconds,
        decision.proposal,
        settled,
    )


def _refuse_single_runner(s: Session, campaign_id: int) -> None:
    """Workers do not share a campaign with a live single-process run (its lease)."""
    row = s.scalar(
        select(CampaignLease).where(
            CampaignLease.campaign_id == campaign_id, CampaignLease.scope == "campaign"
        )
    )
    if row is None:
        return
    if lease_state(row.host, row.pid, row.expires_at, row.released_at, _now()) == HELD:
        raise LeaseHeld(
            f"it is being run by process {row.pid} on {row.host} as a single-worker run; "
            "stop it (Ctrl-C), then start the workers"
        )


# ------------------------------------------------------------------------ stale trials


def _stale(s: Session, campaign_id: int, now: dt.datetime) -> list[tuple[Trial, Any]]:
    """Running trials whose lease is stale, or that have none, with their lease (or None)."""
    stmt = (
        select(Trial, TrialLease)
        .outerjoin(TrialLease, TrialLease.trial_id == Trial.id)
        .where(Trial.campaign_id == campaign_id, Trial.status.in_(OPEN_STATUSES))
        .order_by(Trial.index, Trial.attempt)
    )
    out = []
    for trial, lease in s.execute(stmt).all():
        if lease is None or (
            lease_state(lease.host, lease.pid, lease.expires_at, lease.released_at, now) == STALE
        ):
            out.append((trial, lease))
    return out


def stale_trial_ids(s: Session, campaign_id: int) -> list[int]:
    """The ids :func:`settle_stale` would settle now (a read; nothing is changed)."""
    return [trial.id for trial, _ in _stale(s, campaign_id, _now())]


def settle_stale(s: Session, campaign_id: int, reason: str) -> list[int]:
    """Mark running trials whose lease is stale (or that have none) interrupted; revoke the
    leases (token + 1, so the old holder's fenced writes fail). Their trial ids."""
    now = _now()
    settled = []
    for trial, lease in _stale(s, campaign_id, now):
        if lease is not None:
            age = (now - lease.heartbeat_at).total_seconds()
            why = f"{reason}: worker {lease.worker} sent no heartbeat for {age:.0f} s"
            s.execute(
                update(TrialLease)
                .where(TrialLease.trial_id == trial.id, TrialLease.token == lease.token)
                .values(token=lease.token + 1, released_at=now, expires_at=now)
                .execution_options(synchronize_session=False)
            )
        else:
            why = f"{reason}: left running by a run that ended without closing it"
        write_status(s, trial, TrialStatus.INTERRUPTED, why, now=now)
        settled.append(trial.id)
    s.flush()
    return settled


# ------------------------------------------------------------------------ fencing


class TrialFence:
    """Checked in every write of the worker's Store while it runs ``claim``'s trial."""

    def __init__(self, claim: Claim) -> None:
        self.claim = claim

    def __call__(self, s: Session, *, lock: bool = False) -> None:
        """LeaseLost unless the lease is still this claim's; ``lock`` holds its row till
        the transaction ends (the status write: no takeover slips in before it commits)."""
        stmt = select(TrialLease.token, TrialLease.released_at).where(
            TrialLease.trial_id == self.claim.trial_id
        )
        row = s.execute(stmt.with_for_update() if lock else stmt).first()
        if row is None or row[0] != self.claim.token or row[1] is not None:
            raise LeaseLost(
                f"worker {self.claim.worker} lost the lease of trial {self.claim.index} "
                f"(attempt {self.claim.attempt}): it sent no heartbeat for "
                f"{self.claim.grace_seconds:g} s and another worker settled the trial; "
                "nothing of it is written"
            )


def renew_trial(s: Session, claim: Claim) -> bool:
    """Push the trial's lease on; False when it is no longer this worker's."""
    return renew_row(s, TrialLease.trial_id, claim.trial_id, claim.token, claim.grace_seconds)


def release_trial(s: Session, claim: Claim) -> None:
    """The trial is closed: its lease ends (no longer renewed, never taken over)."""
    release_row(s, TrialLease.trial_id, claim.trial_id, claim.token)
