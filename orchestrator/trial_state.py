"""How a trial attempt lives: its states, their named sets and the moves between them.

After Optuna's ``optuna/trial/_state.py`` and Ax's ``core/trial_status.py`` (the lifecycle
drawn here, the named sets beside the enum), with the moves declared as a from -> to table
as bluesky's ``RunEngineStateMachine`` does::

          begin_trial / claim_trial          (a new row)
              |                 |
              v                 v
          proposed ---------> running
              |                 |
              +--------+--------+     finish_trial, mark_trial, settle_running,
                       |              settle_stale (a lease taken over)
                       v
     completed    failed    abandoned    interrupted      (final: never left)

``PROPOSED`` is a setting chosen, nothing sent yet; ``RUNNING`` is being measured. A final
attempt is never written again: ``FAILED`` is retried and ``INTERRUPTED`` (Ctrl-C, a killed
worker, a lost rig) re-run as a NEW attempt of the same slot; ``ABANDONED`` is never
proposed again. The stored value is the enum's string, so the database and the JSON read as
before. Every status write goes through ``check_transition`` (the store's one status write,
``orchestrator/store/trial_status.py``, calls it).
"""

from __future__ import annotations

import enum
from collections.abc import Mapping

from orchestrator.store.errors import BadStatus, IllegalTransition, TrialClosed


class TrialStatus(enum.StrEnum):
    PROPOSED = "proposed"
    RUNNING = "running"
    COMPLETED = "completed"
    FAILED = "failed"
    ABANDONED = "abandoned"
    INTERRUPTED = "interrupted"

    def is_final(self) -> bool:
        """True for the states an attempt never leaves."""
        return self in FINAL_STATUSES


class CampaignStatus(enum.StrEnum):
    CREATED = "created"
    RUNNING = "running"
    COMPLETED = "completed"
    STOPPED = "stopped"
    FAILED = "failed"
    INTERRUPTED = "interrupted"


# Not closed yet: what a resume settles as interrupted, and the settings a proposal must
# treat as pending (their data is still to come).
OPEN_STATUSES: frozenset[TrialStatus] = frozenset({TrialStatus.PROPOSED, TrialStatus.RUNNING})
FINAL_STATUSES: frozenset[TrialStatus] = frozenset(set(TrialStatus) - OPEN_STATUSES)
# Measured or being measured: a setting a rig need not be sent to again (its data is
# there or on its way; Ax's STATUSES_EXPECTING_DATA).
EXPECTING_DATA: frozenset[TrialStatus] = OPEN_STATUSES | {TrialStatus.COMPLETED}
# What a new row may start as (``begin_trial``; a worker's claim starts it running).
NEW_STATUSES: frozenset[TrialStatus] = OPEN_STATUSES

# The declared moves: from (None: no row yet) -> the states it may become. Anything else
# is refused, so a final attempt is never rewritten and a slot is re-run as a new attempt.
TRANSITIONS: Mapping[TrialStatus | None, frozenset[TrialStatus]] = {
    None: NEW_STATUSES,
    TrialStatus.PROPOSED: frozenset({TrialStatus.RUNNING}) | FINAL_STATUSES,
    TrialStatus.RUNNING: FINAL_STATUSES,
    **{final: frozenset() for final in FINAL_STATUSES},
}

TRIAL_STATUSES: tuple[str, ...] = tuple(s.value for s in TrialStatus)
# The final ones as strings, in the enum's order (for messages and old callers).
FINAL_VALUES: tuple[str, ...] = tuple(s.value for s in TrialStatus if s in FINAL_STATUSES)
CAMPAIGN_STATUSES: tuple[str, ...] = tuple(s.value for s in CampaignStatus)


def trial_status(value: str) -> TrialStatus:
    """``value`` as a TrialStatus, else BadStatus naming the known ones."""
    try:
        return TrialStatus(value)
    except ValueError:
        raise BadStatus(f"status: expected one of {TRIAL_STATUSES}, got {value!r}") from None


def check_transition(old: str | None, new: str, what: str = "the trial") -> TrialStatus:
    """``new`` as a TrialStatus if a trial in ``old`` (None: a new row) may become it.

    Raises:
        BadStatus: ``new`` is no trial status. TrialClosed: ``old`` is final (a kind of
        IllegalTransition). IllegalTransition: any other move the table does not declare.
    """
    target = trial_status(new)
    source = None if old is None else trial_status(old)
    allowed = TRANSITIONS[source]
    if target in allowed:
        return target
    if source is not None and source.is_final():
        raise TrialClosed(f"{what} is already closed ({source}); begin a new attempt instead")
    names = ", ".join(sorted(allowed)) or "nothing"
    start = "a new trial" if source is None else f"a {source} trial"
    raise IllegalTransition(f"status: {start} cannot become {target.value!r} (only {names})")


class ApprovalState(enum.StrEnum):
    """A proposal under ``optimiser.approve``: waiting, then approved, rejected or timed out."""

    WAITING = "waiting"
    APPROVED = "approved"
    REJECTED = "rejected"
    TIMED_OUT = "timed_out"
