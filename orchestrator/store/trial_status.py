"""The one write of a trial's status (after Optuna's ``check_trial_is_updatable``).

Every status a trial row gets, one rig or many (``begin_trial``, a worker's claim,
``finish_trial``, ``mark_trial``, ``settle_running``, a stale lease taken over), is set
here: the move is checked against ``trial_state.TRANSITIONS``, a worker's write against its
lease token, and the UPDATE itself names the status it was read with, so a trial another
process closed in the meantime (a takeover, a second resume) is refused, not overwritten.
A refusal raises inside the write transaction, which then leaves the row as it was.
"""

from __future__ import annotations

import datetime as dt
from typing import TYPE_CHECKING, Any, Protocol, cast

from sqlalchemy import CursorResult, update

from orchestrator.store.errors import IllegalTransition
from orchestrator.store.models import Trial
from orchestrator.store.records import utcnow
from orchestrator.trial_state import TrialStatus, check_transition

if TYPE_CHECKING:
    from sqlalchemy.orm import Session


class StatusFence(Protocol):
    """What a status write asks of a worker's lease (store/claims.py ``TrialFence``): raise
    LeaseLost unless the lease is still the writer's, with its row locked when ``lock``."""

    def __call__(self, s: Session, *, lock: bool = False) -> None: ...


def write_status(
    s: Session,
    row: Trial,
    new: str,
    reason: str | None = None,
    *,
    now: dt.datetime | None = None,
    fence: StatusFence | None = None,
) -> TrialStatus:
    """Set ``row``'s status to ``new`` (and its reason; a final one also ends it), if allowed.

    ``row`` is new (not yet flushed: its first status) or read in ``s``. ``fence`` is the
    lease of the worker running the trial: its token is checked with the lease row locked.

    Raises:
        BadStatus: no such status. IllegalTransition (TrialClosed from a final status):
        the move is not in the table. LeaseLost: ``fence``'s lease is no longer its own.
    """
    what = "a new trial" if row.id is None else f"trial_id: trial {row.id}"
    status = check_transition(row.status, new, what)
    ended = (now or utcnow()) if status.is_final() else row.finished_at
    if row.id is None:  # an INSERT: nobody else can have written it
        row.status, row.reason, row.finished_at = status.value, reason, ended
        return status
    if fence is not None:
        fence(s, lock=True)
    done = cast(
        "CursorResult[Any]",
        s.execute(
            update(Trial)
            .where(Trial.id == row.id, Trial.status == row.status)
            .values(status=status.value, reason=reason, finished_at=ended)
            .execution_options(synchronize_session="fetch"),
        ),
    )
    if done.rowcount != 1:  # changed since it was read: say to what
        s.refresh(row)
        check_transition(row.status, new, what)
        raise IllegalTransition(f"{what}: its status changed to {row.status!r} meanwhile")
    return status
