"""The researcher in the loop, in the database: enqueued settings and approvals (issue 28).

Both go through the database, so ``tentacle enqueue`` and ``tentacle approve`` work from any
computer while the campaign runs, and a resumed campaign finds them as the uninterrupted one
did:

- a queued setting (``queued_settings``) is taken by the trial that runs it, in the
  transaction that inserts that trial (``take_queued``, called by ``Store.begin_trial`` and a
  worker's claim), so two rigs never take the same one and a re-run attempt takes nothing;
- an approval (``trial_approvals``) is one row per attempt that asked, ``waiting`` until a
  researcher decides (``decide``) or the runner gives up (``time_out``).

Every enqueue, approval and rejection is also handed to :func:`record_event`, the one place
the audit log (``results audit``) is fed from.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import logging
from typing import TYPE_CHECKING, Any

from sqlalchemy import select, update

from orchestrator.store import audit as audit_log
from orchestrator.store.models import QueuedSetting, Trial, TrialApproval
from orchestrator.trial_state import ApprovalState, TrialStatus

if TYPE_CHECKING:
    from sqlalchemy.orm import Session

    from orchestrator.store.sessions import StoreBase

log = logging.getLogger("tentacle.audit")
ENQUEUED = "enqueued"  # the phase of an enqueued trial's proposal


def _now() -> dt.datetime:
    return dt.datetime.now(dt.UTC).replace(tzinfo=None)


def who() -> str:
    """The OS user and host that asked (``user@host``), as the audit log has them."""
    user, host = audit_log.who()
    return f"{user}@{host}"


def record_event(
    session: Session, campaign_id: int, action: str, trial_index: int | None, detail: str
) -> None:
    """One researcher action on a campaign (enqueue, approve, reject) as a row of the audit
    log (``results audit``), in ``session``'s transaction: it commits with the action."""
    audit_log.record(session, campaign_id, action, trial_index=trial_index, detail=detail)
    log.info("campaign %d: %s (trial %s): %s", campaign_id, action, trial_index, detail)


# ---------------------------------------------------------------------------- the queue


@dataclasses.dataclass(frozen=True)
class Queued:
    id: int
    frequency_hz: float
    amplitude_deg: float
    note: str | None
    enqueued_at: dt.datetime
    enqueued_by: str
    trial_id: int | None


def _queued(row: QueuedSetting) -> Queued:
    return Queued(
        row.id,
        row.frequency_hz,
        row.amplitude_deg,
        row.note,
        row.enqueued_at,
        row.enqueued_by,
        row.trial_id,
    )


def enqueue(
    store: StoreBase, campaign_id: int, frequency_hz: float, amplitude_deg: float, note: str | None
) -> Queued:
    """Add a setting to the campaign's queue (checked by the caller against the space)."""
    by = who()
    with store.writing(fenced=False) as s:
        row = QueuedSetting(
            campaign_id=campaign_id,
            frequency_hz=float(frequency_hz),
            amplitude_deg=float(amplitude_deg),
            note=note,
            enqueued_at=_now(),
            enqueued_by=by,
        )
        s.add(row)
        s.flush()
        detail = f"{frequency_hz:g} Hz, {amplitude_deg:g} deg by {by}" + (
            f": {note}" if note else ""
        )
        record_event(s, campaign_id, "enqueue", None, detail)
        return _queued(row)


def queue_of(s: Session, campaign_id: int, *, waiting_only: bool = True) -> list[Queued]:
    """The campaign's queued settings, oldest first (those not taken yet, by default)."""
    stmt = select(QueuedSetting).where(QueuedSetting.campaign_id == campaign_id)
    if waiting_only:
        stmt = stmt.where(QueuedSetting.trial_id.is_(None), QueuedSetting.taken_at.is_(None))
    return [_queued(r) for r in s.scalars(stmt.order_by(QueuedSetting.id))]


def next_queued(store: StoreBase, campaign_id: int) -> Queued | None:
    from orchestrator.store import schema

    if not schema.reached(store.revision, schema.RESEARCHER_REVISION):
        return None  # a database from before the queue (read-only): nothing queued
    with store.reading() as s:
        waiting = queue_of(s, campaign_id)
    return waiting[0] if waiting else None


def queued_proposal(q: Queued) -> dict[str, Any]:
    """The proposal details an enqueued trial is stored with (no hyperparameters: the next
    proposal warm-starts from the last model's, as if the enqueued trial had been its)."""
    return {
        "phase": ENQUEUED,
        "acquisition": ENQUEUED,
        "setting": {"frequency_hz": q.frequency_hz, "amplitude_deg": q.amplitude_deg},
        "queue_id": q.id,
        "enqueued_by": q.enqueued_by,
        "note": q.note,
    }


def take_queued(s: Session, details: Any, trial_id: int) -> None:
    """The queued setting an enqueued trial's details name, taken by ``trial_id`` (in the
    transaction that inserts the trial). A re-run attempt of it takes nothing."""
    queue_id = details.get("queue_id") if isinstance(details, dict) else None
    if queue_id is None:
        return
    s.execute(
        update(QueuedSetting)
        .where(QueuedSetting.id == int(queue_id), QueuedSetting.trial_id.is_(None))
        .values(trial_id=trial_id, taken_at=_now())
        .execution_options(synchronize_session=False)
    )


# ---------------------------------------------------------------------------- approvals


@dataclasses.dataclass(frozen=True)
class Approval:
    id: int
    trial_id: int
    index: int
    frequency_hz: float
    amplitude_deg: float
    worker: str | None
    state: ApprovalState
    reason: str | None
    requested_at: dt.datetime
    decided_at: dt.datetime | None
    decided_by: str | None


def _approval(row: TrialApproval) -> Approval:
    return Approval(
        row.id,
        row.trial_id,
        row.index,
        row.frequency_hz,
        row.amplitude_deg,
        row.worker,
        ApprovalState(row.state),
        row.reason,
        row.requested_at,
        row.decided_at,
        row.decided_by,
    )


def slot_approved(store: StoreBase, campaign_id: int, index: int) -> bool:
    """Whether an earlier attempt of the slot was approved (its re-run needs no new one)."""
    with store.reading() as s:
        row = s.scalar(
            select(TrialApproval.id).where(
                TrialApproval.campaign_id == campaign_id,
                TrialApproval.index == index,
                TrialApproval.state == ApprovalState.APPROVED,
            )
        )
    return row is not None


def request_approval(
    store: StoreBase,
    campaign_id: int,
    trial_id: int,
    index: int,
    setting: tuple[float, float],
    worker: str | None,
) -> Approval:
    with store.writing(fenced=False) as s:
        row = TrialApproval(
            campaign_id=campaign_id,
            trial_id=trial_id,
            index=index,
            frequency_hz=float(setting[0]),
            amplitude_deg=float(setting[1]),
            worker=worker,
            state=ApprovalState.WAITING,
            requested_at=_now(),
        )
        s.add(row)
        s.flush()
        return _approval(row)


def approval(store: StoreBase, approval_id: int) -> Approval:
    with store.reading() as s:
        row = s.get(TrialApproval, approval_id)
        assert row is not None
        return _approval(row)


def waiting(s: Session, campaign_id: int) -> list[Approval]:
    """The proposals waiting now (their trial still proposed), by slot."""
    proposed = select(Trial.id).where(
        Trial.campaign_id == campaign_id, Trial.status == TrialStatus.PROPOSED
    )
    stmt = select(TrialApproval).where(
        TrialApproval.campaign_id == campaign_id,
        TrialApproval.state == ApprovalState.WAITING,
        TrialApproval.trial_id.in_(proposed),
    )
    return [_approval(r) for r in s.scalars(stmt.order_by(TrialApproval.index))]


def decide(
    store: StoreBase,
    campaign_id: int,
    state: ApprovalState,
    reason: str | None,
    index: int | None = None,
) -> list[Approval]:
    """Approve or reject the waiting proposals (all of them, or the one of slot ``index``)."""
    by = who()
    now = _now()
    proposed = select(Trial.id).where(
        Trial.campaign_id == campaign_id, Trial.status == TrialStatus.PROPOSED
    )
    with store.writing(fenced=False) as s:
        rows = list(
            s.scalars(
                select(TrialApproval).where(
                    TrialApproval.campaign_id == campaign_id,
                    TrialApproval.state == ApprovalState.WAITING,
                    TrialApproval.trial_id.in_(proposed),  # not one a kill -9 left behind
                    *(() if index is None else (TrialApproval.index == index,)),
                )
            )
        )
        for row in rows:
            row.state, row.reason, row.decided_at, row.decided_by = state, reason, now, by
            detail = f"{row.frequency_hz:g} Hz, {row.amplitude_deg:g} deg by {by}"
            record_event(s, campaign_id, _ACTIONS[state], row.index, detail + _colon(reason))
        s.flush()
        return [_approval(r) for r in rows]


def time_out(store: StoreBase, approval_id: int, reason: str) -> Approval:
    """The runner gave up waiting: a decision that came meanwhile stands."""
    with store.writing(fenced=False) as s:
        row = s.get(TrialApproval, approval_id)
        assert row is not None
        if row.state == ApprovalState.WAITING:
            row.state, row.reason, row.decided_at = ApprovalState.TIMED_OUT, reason, _now()
        return _approval(row)


_ACTIONS = {ApprovalState.APPROVED: "approve", ApprovalState.REJECTED: "reject"}


def _colon(reason: str | None) -> str:
    return f": {reason}" if reason else ""
