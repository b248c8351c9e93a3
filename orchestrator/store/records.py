"""The frozen records the Store hands out, and how they are copied from ORM rows.

Records, not ORM objects: nothing a caller holds reaches back into a session. The small
helpers here (finite floats, attribute-or-key lookups) are shared by the store's writers.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import json
import math
from collections.abc import Mapping
from typing import Any

from orchestrator.store.models import Campaign, Rescore, Trial


@dataclasses.dataclass(frozen=True)
class CampaignRecord:
    id: int
    name: str
    yaml_text: str
    config_hash: str
    software_version: str
    status: str
    status_reason: str | None
    created_at: dt.datetime
    updated_at: dt.datetime


# The proposal phase of a trial entered by `tentacle results import` (its provenance is in
# its proposal: file, sha256, row, when, who).
IMPORTED_PHASE = "imported"


@dataclasses.dataclass(frozen=True)
class TrialRecord:
    """One trial row. Angles in degrees only where the name says so; everything else SI."""

    id: int
    campaign_id: int
    index: int
    attempt: int
    status: str
    reason: str | None
    frequency_hz: float
    amplitude_deg: float
    ratio: float | None
    offset_deg: float
    objective: float | None
    twi: float | None
    tip_deflection_rad: float | None
    thrust_mean_n: float | None
    thrust_std_n: float | None
    scores: dict[str, Any] | None
    truth_twi: float | None
    truth_tip_deflection_rad: float | None
    truth_thrust_mean_n: float | None
    started_at: dt.datetime | None
    finished_at: dt.datetime | None
    duration_seconds: float | None
    wall_seconds: float | None
    proposal_phase: str | None
    acquisition_value: float | None
    posterior_mean: float | None
    posterior_std: float | None
    overexploit_retries: int | None
    fit_seconds: float | None
    generation_seconds: float | None
    proposal: dict[str, Any] | None
    estimator_hash: str | None
    recording_meta: dict[str, Any] | None
    frames_expected: int | None
    frames_received: int | None
    frames_dropped: int | None
    crc_errors: int | None
    resyncs: int | None
    stalls: int | None
    reconnects: int | None
    servo_tracking_error_rad: float | None
    quality_valid: bool | None
    quality_reasons: list[str] | None
    # The worker (rig) that ran it, from its lease (trial_leases); None for a single-rig run.
    worker: str | None = None
    # The free robot's swimming speed (None for the tank, and before revision 0006).
    swim_speed_m_s: float | None = None
    # From the audit log (store/audit.py): the reason while the trial is excluded from the
    # model and `best` (its data kept), and its notes, oldest first.
    excluded: str | None = None
    notes: tuple[str, ...] = ()

    @property
    def imported(self) -> bool:
        """Entered from a file by ``results import`` (an observation, never run here)."""
        return self.proposal_phase == IMPORTED_PHASE

    @property
    def wave_shape(self) -> str | None:
        """The shape of the wave the rig played (its recording's waveform); None before a
        recording (a failed or imported trial)."""
        wave = (self.recording_meta or {}).get("waveform") or {}
        shape = wave.get("shape")
        return str(shape) if shape is not None else None

    @property
    def rise_fraction(self) -> float | None:
        """The played asymmetric wave's rising share of the period (None for the symmetric
        shapes, where it means nothing, and before a recording)."""
        wave = (self.recording_meta or {}).get("waveform") or {}
        rise = wave.get("rise_fraction")
        return float(rise) if self.wave_shape == "asymmetric" and rise is not None else None

    @property
    def proposal_seconds(self) -> float | None:
        """Time the optimiser spent on this proposal: model fit plus acquisition search."""
        if self.fit_seconds is None and self.generation_seconds is None:
            return None
        return (self.fit_seconds or 0.0) + (self.generation_seconds or 0.0)

    @property
    def has_truth(self) -> bool:
        return self.truth_twi is not None or self.truth_tip_deflection_rad is not None


@dataclasses.dataclass(frozen=True)
class RescoreRecord:
    id: int
    trial_id: int
    estimator_hash: str
    estimator_name: str
    objective: float | None
    twi: float | None
    tip_deflection_rad: float | None
    thrust_mean_n: float | None
    thrust_std_n: float | None
    scores: dict[str, Any] | None
    created_at: dt.datetime
    swim_speed_m_s: float | None = None  # the trial's own, never rescored (no column)


def utcnow() -> dt.datetime:
    """Naive UTC (SQLite has no time zones; every stored instant is UTC)."""
    return dt.datetime.now(dt.UTC).replace(tzinfo=None)


def _loads(text: str | None) -> Any:
    return None if text is None else json.loads(text)


def _copied(record_type: type, row: Any, **decoded: Any) -> Any:
    """A frozen record from an ORM row: every dataclass field copied from the same-named
    column, except those given already decoded (the JSON columns)."""
    names = (f.name for f in dataclasses.fields(record_type) if f.name not in decoded)
    return record_type(**{name: getattr(row, name) for name in names}, **decoded)


def _campaign_record(row: Campaign) -> CampaignRecord:
    return _copied(CampaignRecord, row)


def _trial_record(
    row: Trial,
    worker: str | None = None,
    excluded: str | None = None,
    notes: tuple[str, ...] = (),
) -> TrialRecord:
    return _copied(
        TrialRecord,
        row,
        worker=worker,
        excluded=excluded,
        notes=notes,
        scores=_loads(row.scores_json),
        proposal=_loads(row.proposal_json),
        recording_meta=_loads(row.recording_json),
        quality_reasons=_loads(row.quality_reasons),
        swim_speed_m_s=_loaded(row, "swim_speed_m_s"),
    )


def _loaded(row: Any, name: str) -> Any:
    """A deferred column's value, or None where the read left it out (an older schema)."""
    from sqlalchemy import inspect

    return None if name in inspect(row).unloaded else getattr(row, name)


def _rescore_record(row: Rescore) -> RescoreRecord:
    return _copied(RescoreRecord, row, scores=_loads(row.scores_json), swim_speed_m_s=None)


def _float(value: Any) -> float | None:
    """A finite float or None (a NaN never reaches a column: it would poison queries)."""
    if value is None:
        return None
    out = float(value)
    return out if math.isfinite(out) else None


def _attr(obj: Any, *names: str) -> Any:
    """The first of ``names`` that ``obj`` has (attribute or mapping key), else None."""
    if obj is None:
        return None
    for name in names:
        if isinstance(obj, Mapping):
            if name in obj:
                return obj[name]
        elif hasattr(obj, name):
            return getattr(obj, name)
    return None


def _as_dict(obj: Any) -> dict[str, Any]:
    if obj is None:
        return {}
    if isinstance(obj, Mapping):
        return dict(obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}
    for method in ("as_dict", "to_dict", "model_dump"):
        if hasattr(obj, method):
            return dict(getattr(obj, method)())
    return {k: v for k, v in vars(obj).items() if not k.startswith("_")}


# Score field names as estimators.types.Scores spells them, with tolerated alternatives.
_SCORE_FIELDS: dict[str, tuple[str, ...]] = {
    "twi": ("twi",),
    "tip_deflection_rad": ("tip_deflection_rad", "tip_deflection"),
    "thrust_mean_n": ("thrust_mean_n", "thrust_mean"),
    "thrust_std_n": ("thrust_std_n", "thrust_std"),
}
