"""The states of a trial attempt (after Optuna's ``optuna/trial/_state.py``).

A trial attempt is ``PROPOSED`` (a setting chosen, nothing sent yet), then ``RUNNING``, and
ends in one final state. ``FAILED`` may be retried as a new attempt of the same slot;
``ABANDONED`` is never proposed again; ``INTERRUPTED`` (Ctrl-C, a killed worker, a lost rig)
is re-run on resume. The stored value is the enum's string, so the database and the JSON
read as before.
"""

from __future__ import annotations

import enum


class TrialStatus(enum.StrEnum):
    PROPOSED = "proposed"
    RUNNING = "running"
    COMPLETED = "completed"
    FAILED = "failed"
    ABANDONED = "abandoned"
    INTERRUPTED = "interrupted"

    def is_final(self) -> bool:
        """True for the states an attempt never leaves."""
        return self not in (TrialStatus.PROPOSED, TrialStatus.RUNNING)


class CampaignStatus(enum.StrEnum):
    CREATED = "created"
    RUNNING = "running"
    COMPLETED = "completed"
    STOPPED = "stopped"
    FAILED = "failed"
    INTERRUPTED = "interrupted"


TRIAL_STATUSES: tuple[str, ...] = tuple(s.value for s in TrialStatus)
FINAL_STATUSES: tuple[str, ...] = tuple(s.value for s in TrialStatus if s.is_final())
CAMPAIGN_STATUSES: tuple[str, ...] = tuple(s.value for s in CampaignStatus)
