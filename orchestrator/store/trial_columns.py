"""What a trial's row and blobs are built from: one builder per part, one blob writer.

``Store.finish_trial`` builds everything here before it opens a transaction (so a value
that cannot be stored fails before anything is written), then writes the columns and the
blobs in one go. Column names come from the metric registry and ``faults.FAULT_FIELDS``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from sqlalchemy.orm import Session

from orchestrator.faults import FAULT_FIELDS
from orchestrator.metric_registry import METRICS, OBJECTIVE_METRICS
from orchestrator.store.blobs import dumps, encode_npy, split_arrays
from orchestrator.store.models import Blob, Trial
from orchestrator.store.records import _as_dict, _attr, _float


@dataclass
class TrialColumns:
    """The columns (name -> value) and blobs (name -> array) of one trial's results."""

    values: dict[str, Any] = field(default_factory=dict)
    blobs: dict[str, NDArray[Any]] = field(default_factory=dict)


def score_columns(scores: Any) -> dict[str, float | None]:
    """The metric columns of a scores object or mapping (the registry's SI names)."""
    return {m.column: _float(_attr(scores, m.score_attribute)) for m in METRICS}


def scalars_json(obj: Any) -> str | None:
    """The non-array fields of a scores-like object as JSON (arrays go to blobs)."""
    if obj is None:
        return None
    data = {k: v for k, v in _as_dict(obj).items() if not isinstance(v, np.ndarray)}
    return dumps(data)


def add_recording(cols: TrialColumns, recording: Any) -> tuple[Any, Any, float | None]:
    """Its arrays and metadata; returns the (quality, truth, duration) it carries."""
    arrays, meta = split_arrays(recording, "recording")
    cols.blobs.update(arrays)
    quality = meta.pop("quality", None)
    truth = meta.pop("truth", None)
    cols.values["recording_json"] = dumps(meta)
    duration = None
    t = arrays.get("recording.t_s")
    if t is not None:
        duration = float(t[-1] - t[0]) if t.size > 1 else 0.0
    return quality, truth, duration


def add_shape(cols: TrialColumns, shape: Any) -> None:
    arrays, meta = split_arrays(shape, "shape")
    cols.blobs.update(arrays)
    cols.blobs["shape.meta"] = np.frombuffer(dumps(meta).encode(), dtype=np.uint8)


def add_truth(cols: TrialColumns, truth: Any) -> None:
    """The simulator's ground truth: its arrays, and ``truth_<metric column>`` values."""
    arrays, _meta = split_arrays(truth, "truth")
    cols.blobs.update(arrays)
    for m in (m for m in OBJECTIVE_METRICS if m.truth):
        cols.values[f"truth_{m.column}"] = _float(_attr(truth, m.score_attribute))


def add_scores(cols: TrialColumns, scores: Any) -> None:
    cols.values.update(score_columns(scores))
    cols.values["scores_json"] = scalars_json(scores)
    for k, v in _as_dict(scores).items():
        if isinstance(v, np.ndarray):
            cols.blobs[f"scores.{k}"] = v


def add_quality(cols: TrialColumns, quality: Any) -> None:
    """Fault counts, servo tracking and the verdict on the recording."""
    for name in FAULT_FIELDS:
        v = _attr(quality, name)
        cols.values[name] = None if v is None else int(v)
    cols.values["servo_tracking_error_rad"] = _float(_attr(quality, "servo_tracking_error_rad"))
    valid = _attr(quality, "valid")
    cols.values["quality_valid"] = None if valid is None else bool(valid)
    reasons = _attr(quality, "reasons")
    cols.values["quality_reasons"] = None if reasons is None else dumps(list(reasons))


Encoded = dict[str, tuple[NDArray[Any], bytes]]


def encode_blobs(blobs: dict[str, NDArray[Any]]) -> Encoded:
    """Every array as ``.npy`` bytes, encoded before the transaction opens."""
    return {name: (arr, encode_npy(arr)) for name, arr in blobs.items()}


def write_blobs(s: Session, trial_id: int, encoded: Encoded) -> None:
    """The one blob writer: one ``blobs`` row per array of a trial."""
    for name, (arr, data) in encoded.items():
        s.add(
            Blob(
                trial_id=trial_id,
                name=name,
                dtype=arr.dtype.str,
                shape=json.dumps(list(arr.shape)),
                data=data,
            )
        )


def new_trial_row(
    campaign_id: int,
    index: int,
    attempt: int,
    frequency_hz: float,
    amplitude_deg: float,
    ratio: float | None,
    offset_deg: float,
    proposal: Any,
    started_at: Any,
) -> Trial:
    """A new attempt's row: the setting, and the proposal's details (a mapping or a
    dataclass: its phase, acquisition value, posterior mean/std, over-exploitation retries,
    fit and generation seconds to columns, the whole of it to ``proposal_json``). The one
    place a trial row is built (``Store.begin_trial`` and a worker's claim); its status is
    the caller's to set, through ``write_status``."""
    details = _as_dict(proposal)
    retries = _attr(details, "overexploit_retries")
    return Trial(
        campaign_id=campaign_id,
        index=int(index),
        attempt=int(attempt),
        frequency_hz=float(frequency_hz),
        amplitude_deg=float(amplitude_deg),
        ratio=_float(ratio),
        offset_deg=float(offset_deg),
        started_at=started_at,
        proposal_phase=_attr(details, "phase", "proposal_phase"),
        acquisition_value=_float(_attr(details, "acquisition_value")),
        posterior_mean=_float(_attr(details, "posterior_mean")),
        posterior_std=_float(_attr(details, "posterior_std")),
        overexploit_retries=None if retries is None else int(retries),
        fit_seconds=_float(_attr(details, "fit_seconds")),
        generation_seconds=_float(_attr(details, "generation_seconds")),
        proposal_json=dumps(details) if details else None,
    )
