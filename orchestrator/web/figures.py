"""The data behind the dashboard's plots, as plain JSON (the browser draws it with plotly.js).

The preparation is ``orchestrator.reports.write``'s, shared with ``tentacle results plot``: Fig. 5's
per-amplitude series (``fig5_series``), the GP posterior grid (``posterior_grid``, the
optimiser's own model refitted on the completed trials) and one trial's centerlines over a
cycle (``cycle_centerlines``). These plot documents are display-ready (docs/interfaces.md,
"Units"): angles in degrees and the posterior in the objective's display unit, each name
or ``label`` saying which.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from orchestrator.metric_registry import metric
from orchestrator.reports import write as reports
from orchestrator.store.blobs import jsonable
from orchestrator.store.store import Store, TrialRecord
from orchestrator.trial_state import TrialStatus

# The GP refit is cubic in the number of trials: beyond this many completed trials the
# posterior is refitted on an evenly spaced subset (the page says so).
POSTERIOR_MAX_TRIALS = 150
POSTERIOR_GRID = 40
# A running campaign's posterior is refitted at most this often (the fit takes CPU from the
# lab PC the campaign itself runs on); in between the page shows the last fit.
POSTERIOR_MIN_INTERVAL_S = 60.0
# Raw traces are decimated to at most this many points per channel for the browser.
TRACE_POINTS = 2000


def fig5_document(trials: Sequence[TrialRecord], f0_hz: float) -> dict[str, Any]:
    series = reports.fig5_series(trials, f0_hz)
    return {"f0_hz": f0_hz, "series": jsonable(series)}


class PosteriorCache:
    """One posterior per (campaign, completed trials): a refit only when a trial was added."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        # campaign id -> (completed trial ids, monotonic time of the fit, document)
        self._cache: dict[int, tuple[tuple[int, ...], float, dict[str, Any]]] = {}

    def get(self, campaign_id: int, trials: Sequence[TrialRecord], config: Any) -> dict[str, Any]:
        done = [t for t in trials if t.status == TrialStatus.COMPLETED and t.objective is not None]
        ids = tuple(t.id for t in done)
        with self._lock:  # one refit at a time: the GP fit is the server's heaviest work
            hit = self._cache.get(campaign_id)
            fresh = hit is not None and (
                hit[0] == ids or time.monotonic() - hit[1] < POSTERIOR_MIN_INTERVAL_S
            )
            if not fresh:
                doc = posterior_document(done, config, trials)
                self._cache[campaign_id] = (ids, time.monotonic(), doc)
            return self._cache[campaign_id][2]


def posterior_document(
    done: Sequence[TrialRecord], config: Any, trials: Sequence[TrialRecord] | None = None
) -> dict[str, Any]:
    """The posterior grid, the trials on it and ``best`` (:func:`best_document`), display
    units; ``trials`` (every attempt, for the best by the model) defaults to ``done``."""
    used = list(done)
    if len(used) > POSTERIOR_MAX_TRIALS:
        picks = np.linspace(0, len(used) - 1, POSTERIOR_MAX_TRIALS).round().astype(int)
        used = [used[i] for i in picks]
    post = reports.posterior_grid(used, config, n=POSTERIOR_GRID)
    objective = metric(config.objective.metric)
    doc: dict[str, Any] = {
        "metric": config.objective.metric,
        "label": objective.header,  # mean/std/objective below are in its display unit
        "f0_hz": config.f0_hz,
        "completed": len(done),
        "fitted_on": len(used),
    }
    if post is None:
        return doc | {"grid": None}
    scale = objective.display_scale
    doc["grid"] = {
        "frequency_hz": post["frequency_hz"][0],
        "amplitude_deg": post["amplitude_deg"][:, 0],
        "mean": post["mean"] * scale,
        "std": post["std"] * scale,
    }
    doc["trials"] = {
        "frequency_hz": post["trials_f"],
        "amplitude_deg": post["trials_a"],
        "objective": post["trials_y"] * scale,
        "index": post["trials_index"],
    }
    doc["best"] = best_document(config, done if trials is None else trials)
    return jsonable(doc)


def best_document(config: Any, trials: Sequence[TrialRecord]) -> dict[str, Any] | None:
    """The best observed trial and the best by the model (its 95 % credible interval), in
    display units: ``amplitude_deg`` and the objective's display unit. None where the best
    by the model is not offered (below two completed trials, rigs that differ)."""
    from orchestrator.reports.best_by_model import best_or_none

    best = best_or_none(config, trials)
    if best is None:
        return None
    scale = metric(config.objective.metric).display_scale
    deg = float(np.degrees(1.0))
    model, measured = best["model"], best["measured"]
    return {
        "credibility": best["credibility"],
        "model": {
            "frequency_hz": model["frequency_hz"],
            "amplitude_deg": model["amplitude_rad"] * deg,
            "mean": model["posterior_mean"] * scale,
            "ci_low": model["ci_low"] * scale,
            "ci_high": model["ci_high"] * scale,
            "nearest_trial": model["nearest_trial"]["index"],
        },
        "observed": {
            "frequency_hz": measured["frequency_hz"],
            "amplitude_deg": measured["amplitude_rad"] * deg,
            "objective": measured["objective"] * scale,
            "index": measured["index"],
        },
    }


def _decimated(n: int) -> np.ndarray:
    step = max(1, -(-n // TRACE_POINTS))
    return np.arange(0, n, step)


def traces_document(store: Store, trial: TrialRecord, length_m: float) -> dict[str, Any]:
    """Raw traces (decimated), q1/q2 over time, centerlines over one cycle (SI; shapes mm)."""
    from orchestrator.store.errors import DamagedRecording

    doc: dict[str, Any] = {"recording": None, "shape": None, "cycle": None, "damaged": None}
    try:
        blobs = store.blobs(trial.id)
    except DamagedRecording as exc:  # the page says so instead of failing
        doc["damaged"] = str(exc)
        return doc
    if "recording.t_s" in blobs:
        keep = _decimated(blobs["recording.t_s"].shape[0])
        rec = {"t_s": blobs["recording.t_s"][keep]}
        for name in ("commanded_angle_rad", "measured_angle_rad", "pressure_kpa", "thrust_n"):
            arr = blobs.get(f"recording.{name}")
            if arr is not None:
                rec[name] = arr[keep].T if arr.ndim == 2 else arr[keep]
        doc["recording"] = rec
    coords = blobs.get("shape.coords")
    if coords is not None and coords.shape[0] > 0:
        keep = _decimated(coords.shape[0])
        t = blobs.get("shape.t_s", np.arange(coords.shape[0], dtype=np.float64))
        doc["shape"] = {"t_s": t[keep], "coords": coords[keep].T}
        if "truth.q" in blobs and "truth.t_s" in blobs:
            tk = _decimated(blobs["truth.t_s"].shape[0])
            doc["shape"]["truth_t_s"] = blobs["truth.t_s"][tk]
            doc["shape"]["truth_q"] = blobs["truth.q"][tk].T
    doc["cycle"] = reports.cycle_centerlines(blobs, trial.frequency_hz, length_m)
    return jsonable(doc)


def pareto_document(config: Any, trials: Sequence[TrialRecord]) -> dict[str, Any]:
    """The Pareto view of a campaign with several objectives, in display units: every
    completed trial's objective values (``on_front``, ``feasible``), the reference point and
    the hypervolume after each trial (in the display units' product, the maximisation sense
    of ``tentacle results pareto``). ``objectives`` alone (one entry) for a campaign of one
    objective: the page then draws nothing. Imports torch (BoTorch's hypervolume)."""
    from orchestrator.reports.pareto import objectives_of, pareto_report

    metrics, maximize = objectives_of(config)
    doc: dict[str, Any] = {
        "objectives": [
            {"metric": m.name, "label": m.header, "direction": "maximize" if up else "minimize"}
            for m, up in zip(metrics, maximize, strict=True)
        ]
    }
    if len(metrics) < 2:
        return doc
    report = pareto_report(config, trials)
    on_front = {t.id for t in report.front}
    infeasible = set(report.infeasible)
    done = report.completed
    doc["trials"] = {
        "index": [t.index for t in done],
        "values": [[m.to_display(getattr(t, m.column)) for t in done] for m in metrics],
        "on_front": [t.id in on_front for t in done],
        "feasible": [t.index not in infeasible for t in done],
    }
    doc["reference_point"] = [
        m.display_scale * v for m, v in zip(metrics, report.reference_point, strict=True)
    ]
    scale = float(np.prod([m.display_scale for m in metrics]))
    doc["hypervolume"] = {
        "index": [i for i, _ in report.hypervolume],
        "value": [hv * scale for _, hv in report.hypervolume],
    }
    return jsonable(doc)
