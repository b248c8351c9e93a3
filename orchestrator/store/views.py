"""Plain-JSON views of stored records: one definition for `results ... --json` and exports.

The unit rule (docs/interfaces.md, "Units"): values are SI and every name carries its unit
(``tip_deflection_rad``, ``thrust_mean_n``, ``amplitude_rad``, ``duration_seconds``); the
names and units come from ``orchestrator.metric_registry``, and ``UNITS`` repeats them in
every document. The same names are the CSV/parquet columns and the API's DataFrame columns.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Callable, Sequence
from typing import Any

from orchestrator.metric_registry import METRICS, SETTINGS, units
from orchestrator.store.store import FAULT_FIELDS, CampaignRecord, RescoreRecord, TrialRecord
from orchestrator.trial_state import TrialStatus

# The three metrics the twin's truth holds (no spread: the truth is noise-free).
TRUTH_METRICS = tuple(m for m in METRICS if m.name != "thrust_std" and m.truth)

UNITS: dict[str, str] = {
    **units(),
    "objective": "the objective metric's unit",
    "posterior_mean": "the objective metric's unit",
    "posterior_std": "the objective metric's unit",
    "servo_tracking_error_rad": "rad",
    "wave_shape": "triangle, sine or asymmetric (the wave played)",
    "rise_fraction": "1 (the asymmetric wave's rising share of the period)",
    "duration_seconds": "s (device clock)",
    "wall_seconds": "s (host clock)",
    "proposal_seconds": "s (host clock)",
    "timestamps": "UTC, ISO 8601",
}


def iso(value: dt.datetime | None) -> str | None:
    return None if value is None else value.replace(tzinfo=dt.UTC).isoformat()


def campaign_json(
    c: CampaignRecord, counts: dict[str, int] | None = None, lease: str | None = None
) -> dict[str, Any]:
    """``lease`` (held/stale/released, from the lease table) turns a dead run's ``running``
    into ``stale``."""
    from orchestrator.store.liveness import shown_status

    out: dict[str, Any] = {
        "name": c.name,
        "status": shown_status(c.status, lease),
        "status_reason": c.status_reason,
        "config_hash": c.config_hash,
        "software_version": c.software_version,
        "created_at": iso(c.created_at),
        "updated_at": iso(c.updated_at),
    }
    if counts is not None:
        out["trials"] = sum(counts.values())
        out["trials_by_status"] = dict(sorted(counts.items()))
        out["lease"] = lease
    return out


def truth_json(t: TrialRecord) -> dict[str, float | None] | None:
    """The twin's true metrics, or None on hardware."""
    if not t.has_truth and t.truth_thrust_mean_n is None:
        return None
    return {m.json_name: getattr(t, f"truth_{m.column}") for m in TRUTH_METRICS}


def trial_json(t: TrialRecord) -> dict[str, Any]:
    """The per-trial document of ``results show --json`` (flat scalars plus truth/faults)."""
    return {
        "index": t.index,
        "attempt": t.attempt,
        "worker": t.worker,  # the worker (rig) that ran it; None for a single-rig run
        "status": t.status,
        "reason": t.reason,
        **{s.json_name: s.si(getattr(t, s.column)) for s in SETTINGS},
        "wave_shape": t.wave_shape,  # what the rig played (its recording's waveform)
        "rise_fraction": t.rise_fraction,  # the asymmetric wave's alone
        "objective": t.objective,
        **{m.json_name: getattr(t, m.column) for m in METRICS},
        "truth": truth_json(t),
        "proposal_phase": t.proposal_phase,
        "acquisition_value": t.acquisition_value,
        "posterior_mean": t.posterior_mean,
        "posterior_std": t.posterior_std,
        "overexploit_retries": t.overexploit_retries,
        "proposal_seconds": t.proposal_seconds,
        "duration_seconds": t.duration_seconds,
        "wall_seconds": t.wall_seconds,
        "started_at": iso(t.started_at),
        "finished_at": iso(t.finished_at),
        "estimator_hash": t.estimator_hash,
        "quality_valid": t.quality_valid,
        "faults": {name: getattr(t, name) for name in FAULT_FIELDS},
        "excluded": t.excluded,  # the reason while it is left out of the model and best
        "notes": list(t.notes),
    }


def trial_detail_json(t: TrialRecord) -> dict[str, Any]:
    """``results trial --json``: the row plus everything stored as JSON."""
    out = trial_json(t)
    out.update(
        {
            "scores": t.scores,
            "proposal": t.proposal,
            "recording": t.recording_meta,
            "quality_reasons": t.quality_reasons,
            "servo_tracking_error_rad": t.servo_tracking_error_rad,
            "fit_seconds": t.fit_seconds,
            "generation_seconds": t.generation_seconds,
        }
    )
    return out


def rescore_json(r: RescoreRecord) -> dict[str, Any]:
    return {
        "estimator_hash": r.estimator_hash,
        "estimator": r.estimator_name,
        "objective": r.objective,
        **{m.json_name: getattr(r, m.column) for m in METRICS},
        "created_at": iso(r.created_at),
    }


def flat_trial_row(t: TrialRecord) -> dict[str, Any]:
    """One flat row per trial for CSV/parquet/DataFrames: truth and faults as columns."""
    row = trial_json(t)
    truth = row.pop("truth") or {}
    for m in TRUTH_METRICS:
        row[f"truth_{m.json_name}"] = truth.get(m.json_name)
    row.update(row.pop("faults"))
    return row


def best_trial(
    trials: list[TrialRecord],
    direction: str = "maximize",
    feasible: Callable[[TrialRecord], bool] | None = None,
) -> TrialRecord | None:
    """The completed trial with the best objective (ties: the earliest), or None; an
    excluded trial (``results exclude``) is never the best, nor one ``feasible`` refuses
    (a campaign's outcome constraints)."""
    scored = [
        t
        for t in trials
        if t.status == TrialStatus.COMPLETED
        and t.objective is not None
        and t.excluded is None
        and (feasible is None or feasible(t))
    ]
    if not scored:
        return None
    sign = 1.0 if direction == "maximize" else -1.0
    # max() keeps the first of equal keys: the earliest trial wins a tie.
    return max(scored, key=lambda t: sign * float(t.objective))  # type: ignore[arg-type]


def finished_slots(trials: Sequence[TrialRecord], retries: int) -> int:
    """Slots that count toward ``max_trials``, as the runner counts them: the last attempt
    completed or abandoned, or failed more often than the retries allow; an imported trial
    never counts (it was not run here)."""
    by_index: dict[int, list[TrialRecord]] = {}
    for t in trials:
        if t.imported:
            continue
        by_index.setdefault(t.index, []).append(t)
    done = 0
    for attempts in by_index.values():
        last = attempts[-1]
        failed = sum(a.status == TrialStatus.FAILED for a in attempts)
        if last.status in (TrialStatus.COMPLETED, TrialStatus.ABANDONED) or (
            last.status == TrialStatus.FAILED and failed > retries
        ):
            done += 1
    return done
