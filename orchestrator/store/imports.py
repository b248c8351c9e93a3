"""Earlier trials entered into a campaign from a file (``tentacle results import``).

Each becomes a trial row of its own slot after the campaign's last one: status
``completed`` (moved there from ``proposed`` by the one status write), phase ``imported``,
its setting and scores as the file gave them and its provenance in its proposal (file,
sha256, row, when, who). All rows and the audit row that records the import are one
transaction: a file is imported whole or not at all.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
from collections.abc import Sequence
from typing import Any

from sqlalchemy import func, select

from orchestrator.store import leases
from orchestrator.store.audit import AuditAction, record, who
from orchestrator.store.blobs import dumps
from orchestrator.store.errors import AuditRefused
from orchestrator.store.liveness import HELD
from orchestrator.store.models import Campaign, Trial
from orchestrator.store.records import IMPORTED_PHASE, _float, utcnow
from orchestrator.store.sessions import StoreBase
from orchestrator.store.trial_status import write_status
from orchestrator.trial_state import TrialStatus

# The score and truth columns an imported row may fill (the trials table's names).
SCORE_COLUMNS = ("objective", "twi", "tip_deflection_rad", "thrust_mean_n", "thrust_std_n")
TRUTH_COLUMNS = ("truth_twi", "truth_tip_deflection_rad", "truth_thrust_mean_n")


@dataclasses.dataclass(frozen=True)
class ImportedTrial:
    """One checked row of the file, in the trials table's columns and units."""

    row: int  # the file's data row, 1-based (a CSV's line is row + 1)
    frequency_hz: float
    amplitude_deg: float
    ratio: float | None
    offset_deg: float
    scores: dict[str, float | None]  # SCORE_COLUMNS and TRUTH_COLUMNS present in the file
    duration_seconds: float | None = None
    started_at: dt.datetime | None = None
    finished_at: dt.datetime | None = None
    source: dict[str, Any] = dataclasses.field(default_factory=dict)  # its index, campaign


@dataclasses.dataclass(frozen=True)
class ImportSource:
    """The file the trials came from."""

    file: str  # as an absolute path
    sha256: str
    format: str  # csv or parquet


class ImportStore(StoreBase):
    """The Store's import of earlier trials."""

    def import_trials(
        self, campaign_id: int, source: ImportSource, trials: Sequence[ImportedTrial]
    ) -> list[int]:
        """Store ``trials`` as imported observations after the campaign's last slot, with
        one audit row; their indices. AuditRefused while a single-rig run holds the
        campaign (its next slot would collide with theirs): import between runs."""
        if not trials:
            raise AuditRefused(f"{source.file}: no trial to import")
        user, host = who()
        with self.writing() as s:
            self._campaign_row(s, campaign_id)
            # The lock a worker's claim takes (store/claims.py): no claim inserts a slot
            # between the read of the last index below and the import's own rows.
            s.execute(select(Campaign.id).where(Campaign.id == campaign_id).with_for_update())
            lease = leases.info(s, campaign_id) if self._has_leases else None
            if lease is not None and lease.state == HELD:
                raise AuditRefused(
                    f"the campaign is running in process {lease.pid} on {lease.host}; import "
                    "between runs (after it stops), so its slots are not taken from under it"
                )
            top = s.scalar(select(func.max(Trial.index)).where(Trial.campaign_id == campaign_id))
            first = 0 if top is None else top + 1
            now = utcnow()
            for k, t in enumerate(trials):
                _add(s, campaign_id, first + k, t, source, now, f"{user}@{host}")
            last = first + len(trials) - 1
            detail = (
                f"{source.file} (sha256 {source.sha256}, {source.format}): {len(trials)} "
                f"trials as {first} to {last}"
            )
            record(s, campaign_id, AuditAction.IMPORT, detail=detail)
        return list(range(first, first + len(trials)))


def _add(
    s: Any,
    campaign_id: int,
    index: int,
    t: ImportedTrial,
    source: ImportSource,
    now: dt.datetime,
    by: str,
) -> None:
    provenance = {
        "file": source.file,
        "sha256": source.sha256,
        "format": source.format,
        "row": t.row,
        "source": t.source,
        "imported_at": now.replace(tzinfo=dt.UTC).isoformat(),
        "imported_by": by,
    }
    row = Trial(
        campaign_id=campaign_id,
        index=index,
        attempt=1,
        frequency_hz=t.frequency_hz,
        amplitude_deg=t.amplitude_deg,
        ratio=_float(t.ratio),
        offset_deg=t.offset_deg,
        started_at=t.started_at,
        duration_seconds=t.duration_seconds,
        proposal_phase=IMPORTED_PHASE,
        proposal_json=dumps({"phase": IMPORTED_PHASE, "imported": provenance}),
        **{name: _float(value) for name, value in t.scores.items()},
    )
    write_status(s, row, TrialStatus.PROPOSED)
    s.add(row)
    s.flush()
    write_status(s, row, TrialStatus.COMPLETED, now=t.finished_at or now)
