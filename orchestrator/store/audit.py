"""The audit log: one row per change to a campaign's data, with when, who and why.

``record`` is the one write (every exclude, include, note and import goes through it, and
the enqueue, approve and reject of store/researcher.py); ``entries`` reads the log back and
``marks`` reduces it to what each trial carries: whether it is excluded (the last exclude
or include of its index decides) and its notes. Nothing else stores an exclusion, so the
log and what the model sees cannot disagree.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import enum
import getpass
import os
import socket
from collections.abc import Iterable
from typing import TYPE_CHECKING

from sqlalchemy import func, select

from orchestrator.store import schema
from orchestrator.store.errors import AuditRefused
from orchestrator.store.models import AuditEntry, Trial
from orchestrator.store.records import utcnow
from orchestrator.store.sessions import StoreBase
from orchestrator.trial_state import TrialStatus

if TYPE_CHECKING:
    from sqlalchemy.orm import Session


class AuditAction(enum.StrEnum):
    """What an audit row records (the stored string is the value)."""

    EXCLUDE = "exclude"  # a trial's data kept, left out of the model and `best`
    INCLUDE = "include"  # an exclusion undone
    NOTE = "note"  # free text on a trial
    IMPORT = "import"  # earlier trials entered from a file (detail: file, sha256, rows)
    ENQUEUE = "enqueue"  # a setting queued by hand (trial sources)
    APPROVE = "approve"  # a queued or proposed setting approved to run
    REJECT = "reject"  # ... or turned down


@dataclasses.dataclass(frozen=True)
class AuditRecord:
    id: int
    at: dt.datetime  # UTC
    user: str  # the OS user
    host: str
    action: str
    trial_index: int | None
    detail: str


@dataclasses.dataclass(frozen=True)
class TrialMarks:
    """What the audit log says about one trial index."""

    excluded: str | None = None  # the reason, while it is excluded
    notes: tuple[str, ...] = ()


def who() -> tuple[str, str]:
    """(OS user, host) of this process; the numeric uid when the user has no name."""
    try:
        user = getpass.getuser()
    except (KeyError, OSError):  # no USER/LOGNAME and no passwd entry (a bare container)
        user = f"uid {os.getuid()}"
    return user, socket.gethostname()


def record(
    session: Session,
    campaign_id: int,
    action: AuditAction | str,
    *,
    trial_index: int | None = None,
    detail: str = "",
) -> AuditRecord:
    """Add one audit row in the caller's write transaction (so it commits with the change
    it records, or not at all) and return it."""
    user, host = who()
    row = AuditEntry(
        campaign_id=campaign_id,
        at=utcnow(),
        user=user,
        host=host,
        action=AuditAction(action).value,
        trial_index=trial_index,
        detail=detail,
    )
    session.add(row)
    session.flush()
    return _record(row)


def entries(session: Session, campaign_id: int) -> list[AuditRecord]:
    """The campaign's audit log, oldest first."""
    rows = session.scalars(
        select(AuditEntry).where(AuditEntry.campaign_id == campaign_id).order_by(AuditEntry.id)
    )
    return [_record(r) for r in rows]


def marks(log: Iterable[AuditRecord]) -> dict[int, TrialMarks]:
    """Each trial index's exclusion (the last exclude/include decides) and notes."""
    excluded: dict[int, str | None] = {}
    notes: dict[int, list[str]] = {}
    for e in log:
        if e.trial_index is None:
            continue
        if e.action == AuditAction.EXCLUDE:
            excluded[e.trial_index] = e.detail
        elif e.action == AuditAction.INCLUDE:
            excluded[e.trial_index] = None
        elif e.action == AuditAction.NOTE:
            notes.setdefault(e.trial_index, []).append(e.detail)
    return {
        i: TrialMarks(excluded.get(i), tuple(notes.get(i, ()))) for i in sorted({*excluded, *notes})
    }


def _record(row: AuditEntry) -> AuditRecord:
    return AuditRecord(row.id, row.at, row.user, row.host, row.action, row.trial_index, row.detail)


class AuditStore(StoreBase):
    """The Store's audit log: read it; exclude, include and annotate trials through it."""

    def audit_log(self, campaign_id: int) -> list[AuditRecord]:
        """Every recorded change, oldest first (none before revision 0004)."""
        if not schema.reached(self.revision, schema.AUDIT_REVISION):
            return []
        with self.reading() as s:
            return entries(s, campaign_id)

    def exclude_trial(self, campaign_id: int, index: int, reason: str) -> AuditRecord:
        """Leave a completed trial out of the model and ``best`` from the next proposal on;
        its rows and data stay. AuditRefused (nothing written) when it does not apply."""
        if not reason.strip():
            raise AuditRefused("--reason: say why the trial is excluded (it goes in the log)")
        with self.writing() as s:
            last = _last_attempt(s, campaign_id, index)
            if last.status != TrialStatus.COMPLETED:
                raise AuditRefused(
                    f"trial {index} is {last.status}: only a completed trial is an "
                    "observation the model can leave out"
                )
            current = marks(entries(s, campaign_id)).get(index, TrialMarks())
            if current.excluded is not None:
                raise AuditRefused(
                    f"trial {index} is excluded already ({current.excluded}); include it first"
                )
            return record(s, campaign_id, AuditAction.EXCLUDE, trial_index=index, detail=reason)

    def include_trial(self, campaign_id: int, index: int, reason: str = "") -> AuditRecord:
        """Undo an exclusion: the trial is an observation again from the next proposal on."""
        with self.writing() as s:
            _last_attempt(s, campaign_id, index)
            if marks(entries(s, campaign_id)).get(index, TrialMarks()).excluded is None:
                raise AuditRefused(f"trial {index} is not excluded; nothing to include")
            return record(s, campaign_id, AuditAction.INCLUDE, trial_index=index, detail=reason)

    def note_trial(self, campaign_id: int, index: int, text: str) -> AuditRecord:
        """A note on a trial (any status), kept in the log."""
        if not text.strip():
            raise AuditRefused("TEXT: the note is empty")
        with self.writing() as s:
            _last_attempt(s, campaign_id, index)
            return record(s, campaign_id, AuditAction.NOTE, trial_index=index, detail=text)


def _last_attempt(s: Session, campaign_id: int, index: int) -> Trial:
    row = s.scalars(
        select(Trial)
        .where(Trial.campaign_id == campaign_id, Trial.index == index)
        .order_by(Trial.attempt.desc())
    ).first()
    if row is None:
        top = s.scalar(select(func.max(Trial.index)).where(Trial.campaign_id == campaign_id))
        held = "it has no trials yet" if top is None else f"its trials are 0 to {top}"
        raise AuditRefused(f"TRIAL {index}: the campaign has no trial {index} ({held})")
    return row
