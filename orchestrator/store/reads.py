"""The Store's reads of trials: rows as records, blobs decoded, recordings rebuilt."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from typing import Any

from numpy.typing import NDArray
from sqlalchemy import select
from sqlalchemy.orm import Session, undefer_group

from orchestrator.faults import FAULT_FIELDS
from orchestrator.store import schema
from orchestrator.store.audit import TrialMarks, entries, marks
from orchestrator.store.blobs import decode_npy
from orchestrator.store.errors import DamagedRecording
from orchestrator.store.models import Blob, Rescore, Trial, TrialLease
from orchestrator.store.records import RescoreRecord, TrialRecord, _rescore_record, _trial_record
from orchestrator.store.sessions import StoreBase


def campaign_trials(
    s: Session,
    campaign_id: int,
    *,
    workers: bool = True,
    audit: bool = True,
    swim: bool = True,
) -> list[TrialRecord]:
    """All trials of a campaign (index, attempt order), each with the worker of its lease
    (``workers=False`` for a database older than the trial_leases table: worker None) and
    its exclusion and notes from the audit log (``audit=False`` before that table: none).
    An exclusion applies to a slot: every attempt of the index carries it. ``swim=False``
    before the swimming speed's column: it reads None."""
    found = marks(entries(s, campaign_id)) if audit else {}
    none = TrialMarks()

    def record(row: Trial, worker: str | None) -> TrialRecord:
        m = found.get(row.index, none)
        return _trial_record(row, worker, m.excluded, m.notes)

    options = [undefer_group("swim")] if swim else []
    if not workers:
        rows = s.scalars(
            select(Trial)
            .options(*options)
            .where(Trial.campaign_id == campaign_id)
            .order_by(Trial.index, Trial.attempt)
        )
        return [record(r, None) for r in rows]
    stmt = (
        select(Trial, TrialLease.worker)
        .options(*options)
        .outerjoin(TrialLease, TrialLease.trial_id == Trial.id)
        .where(Trial.campaign_id == campaign_id)
        .order_by(Trial.index, Trial.attempt)
    )
    return [record(row, worker) for row, worker in s.execute(stmt).all()]


class TrialReads(StoreBase):
    """Reading trials back (any number of readers beside the one writer)."""

    def trials(self, campaign_id: int) -> list[TrialRecord]:
        """All trials of a campaign, ordered by index then attempt, with their workers."""
        with self.reading() as s:
            workers = schema.reached(self.revision, schema.WORKERS_REVISION)
            audit = schema.reached(self.revision, schema.AUDIT_REVISION)
            swim = schema.reached(self.revision, schema.SWIM_REVISION)
            return campaign_trials(s, campaign_id, workers=workers, audit=audit, swim=swim)

    def _swim(self) -> list[Any]:
        """Load the swimming speed's deferred column where the schema has it."""
        return (
            [undefer_group("swim")] if schema.reached(self.revision, schema.SWIM_REVISION) else []
        )

    def trial(self, trial_id: int) -> TrialRecord | None:
        with self.reading() as s:
            row = s.get(Trial, trial_id, options=self._swim())
            return None if row is None else self._marked(s, row)

    def trial_by_index(
        self, campaign_id: int, index: int, attempt: int | None = None
    ) -> TrialRecord | None:
        """The trial at ``index`` (its last attempt unless ``attempt`` is given)."""
        with self.reading() as s:
            stmt = (
                select(Trial)
                .options(*self._swim())
                .where(Trial.campaign_id == campaign_id, Trial.index == index)
            )
            if attempt is not None:
                stmt = stmt.where(Trial.attempt == attempt)
            row = s.scalars(stmt.order_by(Trial.attempt.desc())).first()
            return None if row is None else self._marked(s, row)

    def _marked(self, s: Session, row: Trial) -> TrialRecord:
        """The row's record with its exclusion and notes (none before the audit log)."""
        if not schema.reached(self.revision, schema.AUDIT_REVISION):
            return _trial_record(row)
        m = marks(entries(s, row.campaign_id)).get(row.index, TrialMarks())
        return _trial_record(row, None, m.excluded, m.notes)

    # ------------------------------------------------------------------ blobs

    def blobs(self, trial_id: int, prefix: str = "") -> dict[str, NDArray[Any]]:
        """The trial's arrays whose names start with ``prefix``, decoded (never unpickled)."""
        with self.reading() as s:
            stmt = select(Blob).where(Blob.trial_id == trial_id)
            if prefix:
                stmt = stmt.where(Blob.name.startswith(prefix, autoescape=True))
            return {b.name: _decoded(b) for b in s.scalars(stmt.order_by(Blob.name))}

    def load_recording(self, trial_id: int) -> Any:
        """Rebuild the trial's drivers.recording.Recording from its blobs (None if absent)."""
        from drivers.recording import Recording, RecordingQuality
        from drivers.waveform import Waveform

        record = self.trial(trial_id)
        arrays = self.blobs(trial_id, "recording.")
        if record is None or not arrays:
            return None
        meta = dict(record.recording_meta or {})
        wave = meta.pop("waveform", None) or {}
        fields: dict[str, Any] = {k.removeprefix("recording."): v for k, v in arrays.items()}
        known = {f.name for f in dataclasses.fields(Recording)}
        extra = {k: v for k, v in meta.items() if k in known}
        if "channels" in extra:
            extra["channels"] = tuple(extra["channels"])
        quality = RecordingQuality(
            **{
                name: getattr(record, name)
                for name in FAULT_FIELDS
                if getattr(record, name) is not None
            },
            servo_tracking_error_rad=record.servo_tracking_error_rad or 0.0,
            valid=True if record.quality_valid is None else record.quality_valid,
            reasons=tuple(record.quality_reasons or ()),
        )
        return Recording(
            **{k: v for k, v in fields.items() if k in known},
            waveform=Waveform(**wave),
            quality=quality,
            **extra,
        )

    def rescores(
        self, campaign_id: int, trial_ids: Sequence[int] | None = None
    ) -> list[RescoreRecord]:
        with self.reading() as s:
            stmt = select(Rescore).join(Trial).where(Trial.campaign_id == campaign_id)
            if trial_ids is not None:
                stmt = stmt.where(Rescore.trial_id.in_(list(trial_ids)))
            rows = s.scalars(stmt.order_by(Rescore.trial_id, Rescore.id))
            return [_rescore_record(r) for r in rows]


def _decoded(blob: Blob) -> NDArray[Any]:
    """A blob's array; DamagedRecording (naming campaign, trial and array) when its bytes
    are not the ``.npy`` array its own dtype and shape columns say was written."""
    try:
        array = decode_npy(blob.data)
        shape = json.loads(blob.shape)
    except ValueError as exc:  # json's errors are ValueErrors too
        cause = str(exc)
    else:
        if array.dtype.str == blob.dtype and list(array.shape) == shape:
            return array
        cause = f"holds {array.dtype.str} {list(array.shape)}, written as {blob.dtype} {shape}"
    trial = blob.trial
    raise DamagedRecording(trial.campaign.name, trial.index, trial.attempt, blob.name, cause)
