"""The store's errors, by name, so callers catch what they mean.

``StoreError`` is bad input at the user's edge (the CLI exits 2 with its message); the
others are ValueErrors a caller's program made, each named after what went wrong.
"""

from __future__ import annotations

from orchestrator.errors import RESUMABLE_EXIT, RunFailed, UserInputError


class StoreError(UserInputError):
    """The database cannot be opened or used (bad path, not a database, schema too new,
    damaged, read-only, locked, disk full). The CLI exits with 2 and this message."""


class DuplicateCampaign(ValueError):
    """A campaign of this name is in the database already (perhaps created a moment ago)."""


CampaignExists = DuplicateCampaign  # its name before the store's errors had a module


class BadStatus(ValueError):
    """A status that is not one of ``TrialStatus``/``CampaignStatus``, or not allowed here."""


class IllegalTransition(BadStatus):
    """A trial status write the lifecycle does not allow (``trial_state.TRANSITIONS``).

    A BadStatus (so a ValueError): the status is one, but not allowed from where the
    trial is, and callers that caught the old refusals of ``begin_trial`` still do."""


class TrialClosed(IllegalTransition):
    """The trial is closed already (a final status): begin a new attempt instead."""


class NotFound(ValueError):
    """No campaign or trial with the id given."""


class DamagedRecording(RunFailed, ValueError):
    """A trial's stored array does not decode (its bytes were damaged on disk or by hand).

    Names the campaign, the trial and the array, so a command over many trials can skip
    this one with a warning and carry on; a command about this trial alone exits 1. A
    ValueError too, as decode_npy's refusals were before it had a name.
    """

    label = "error:"  # nothing was run: a stored trial cannot be read

    def __init__(self, campaign: str, index: int, attempt: int, blob: str, cause: str) -> None:
        self.campaign, self.index, self.attempt, self.blob = campaign, index, attempt, blob
        super().__init__(
            f"campaign {campaign!r}, trial {index} (attempt {attempt}): its stored array "
            f"{blob!r} is damaged ({cause}); the trial's scores are intact"
        )


class DatabaseUnavailable(RunFailed):
    """The database stopped answering (a server restarting, the network gone, an SQLite
    write lock held past the busy timeout) for longer than the campaign waits for it
    (``database_outage_s``). An outage, not bad input: the CLI exits 75, resumable."""

    label = "database unavailable:"
    exit_status = RESUMABLE_EXIT


class AuditRefused(UserInputError):
    """A change the audit log would record does not apply: no such trial, a trial that is
    not completed, one excluded already (or not excluded, for an include), a file to import
    that does not fit the campaign. The CLI exits 2; nothing is written."""
