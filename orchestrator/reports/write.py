"""Figures of a campaign: the paper's Fig. 5, the GP posterior, one trial's traces and shapes.

- ``fig5.png``: thrust (points with +-1 s.d. error bars; the paper's moving average of
  k = 3 only on a regular sweep), tip deflection and TWI against f/f0, each trial coloured
  by its amplitude on one colour scale.
- ``fig5d.png``: the first standing and traveling COD modes of the lowest- and the
  highest-TWI trial (``orchestrator.reports.modes``).
- ``posterior.png``: the GP posterior mean and standard deviation of the objective over
  (f, A), refitted on the completed trials with the optimiser's own model
  (``orchestrator.optimiser.model.fit``), with the trials drawn on it.
- ``trial-<k>.png``: for one trial, the three pressure traces and the servo angle over time,
  and the reconstructed centerlines (``estimators.shape``) over one steady-state cycle, with
  the twin's true shapes dashed when they were stored.

This module prepares the data (shared with the dashboard, ``orchestrator.web.figures``);
``orchestrator.reports.figures`` draws them in the shared style
(``orchestrator.reports.figure_style``), as PNG, PDF or SVG, and
``orchestrator.reports.files`` writes them all into a folder. This module imports
neither of them. matplotlib (Agg) and torch are imported inside the functions: importing
this module is cheap.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from orchestrator.trial_state import TrialStatus

if TYPE_CHECKING:
    from orchestrator.config import CampaignConfig
    from orchestrator.store import TrialRecord

log = logging.getLogger(__name__)

# How many amplitude series Fig. 5 draws before it bins amplitudes into groups.
MAX_SERIES = 6


def moving_average(values: ArrayLike, k: int = 3) -> NDArray[np.float64]:
    """Centred moving average whose window shrinks at the ends (MATLAB's ``movmean(x, k)``).

    For odd ``k`` the window is ``k//2`` samples each side; for even ``k`` it holds
    ``k/2`` samples before and ``k/2 - 1`` after, as ``movmean`` does.
    """
    x = np.asarray(values, dtype=np.float64)
    if x.ndim != 1:
        raise ValueError(f"values: expected a 1-D array, got shape {x.shape}")
    if k < 1:
        raise ValueError(f"k: expected a window of at least 1 sample, got {k}")
    if not np.all(np.isfinite(x)):
        raise ValueError("values: holds NaN or infinite entries")
    before, after = k // 2, (k - 1) // 2
    csum = np.concatenate([[0.0], np.cumsum(x)])
    i = np.arange(x.size)
    lo = np.maximum(i - before, 0)
    hi = np.minimum(i + after + 1, x.size)
    return (csum[hi] - csum[lo]) / (hi - lo)


def _completed(trials: Sequence[TrialRecord]) -> list[TrialRecord]:
    return [t for t in trials if t.status == TrialStatus.COMPLETED]


def amplitude_groups(amplitudes: ArrayLike, max_series: int = MAX_SERIES) -> NDArray[np.float64]:
    """A label per trial: its amplitude, or its bin's mean when there are too many distinct."""
    a = np.asarray(amplitudes, dtype=np.float64)
    rounded = np.round(a, 1)
    distinct = np.unique(rounded)
    if distinct.size <= max_series:
        return rounded
    edges = np.quantile(a, np.linspace(0, 1, max_series + 1))
    which = np.clip(np.searchsorted(edges, a, side="right") - 1, 0, max_series - 1)
    bin_mean = {b: a[which == b].mean() for b in np.unique(which)}
    return np.round(np.array([bin_mean[b] for b in which]), 1)


def is_regular(ratio: ArrayLike, rtol: float = 0.02) -> bool:
    """Whether settings form a regular sweep: 3+ distinct points, equally spaced.

    Only a regular sweep's neighbours are neighbours in the sense of a moving average (the
    paper's k = 3 on its sweep); an optimiser's irregular samples are drawn as points.
    """
    x = np.asarray(ratio, dtype=np.float64)
    if x.size < 3:
        return False
    step = np.diff(x)
    return bool(np.all(step > 0) and np.allclose(step, step.mean(), rtol=rtol, atol=0.0))


def near_duplicates(ratio: ArrayLike, tol: float = 0.005) -> NDArray[np.int64]:
    """A cluster id per sorted point: consecutive points closer than ``tol`` (in f/f0) share
    one, so a figure can say "x n" where markers would hide each other."""
    x = np.asarray(ratio, dtype=np.float64)
    if x.size == 0:
        return np.zeros(0, dtype=np.int64)
    return np.concatenate([[0], np.cumsum(np.diff(x) > tol)]).astype(np.int64)


def fig5_series(trials: Sequence[TrialRecord], f0_hz: float) -> list[dict[str, Any]]:
    """Per amplitude group, sorted by f/f0: ratio, thrust (mean, s.d., its k=3 average),
    tip deflection (deg, for the figure), TWI, trial indices, each trial's own amplitude
    (``amplitudes_deg``: a figure colours by it, not by the group) and whether it is a
    regular sweep (``regular``: only then is the moving average drawn)."""
    done = _completed(trials)
    if not done:
        return []
    groups = amplitude_groups([t.amplitude_deg for t in done])
    out = []
    for g in np.unique(groups):
        members = sorted(
            (t for t, gi in zip(done, groups, strict=True) if gi == g),
            key=lambda t: (t.frequency_hz, t.index),
        )
        ratio = np.array([t.frequency_hz / f0_hz for t in members])
        thrust = _values(members, "thrust_mean_n")
        finite = np.isfinite(thrust)
        smooth = np.full_like(thrust, np.nan)
        if finite.any():
            smooth[finite] = moving_average(thrust[finite], 3)
        out.append(
            {
                "amplitude_deg": float(g),
                "ratio": ratio,
                "index": np.array([t.index for t in members]),
                "amplitudes_deg": np.array([t.amplitude_deg for t in members]),
                "regular": is_regular(ratio),
                "thrust_n": thrust,
                "thrust_std_n": _values(members, "thrust_std_n"),
                "thrust_smooth_n": smooth,
                "tip_deflection_deg": np.degrees(_values(members, "tip_deflection_rad")),
                "twi": _values(members, "twi"),
            }
        )
    return out


def _values(trials: Sequence[TrialRecord], column: str) -> NDArray[np.float64]:
    """A column of the trials as floats, NaN where missing."""
    return np.array([np.nan if getattr(t, column) is None else getattr(t, column) for t in trials])


def _pyplot() -> Any:
    from orchestrator.reports.figure_style import pyplot

    return pyplot()


def posterior_grid(
    trials: Sequence[TrialRecord], config: CampaignConfig, n: int = 60
) -> dict[str, NDArray[np.float64]] | None:
    """GP posterior mean/std of the objective on an n x n (f, A) grid; None below 2 trials."""
    from orchestrator.optimiser import model as gp

    done = [t for t in _completed(trials) if t.objective is not None]
    if len(done) < 2:
        return None
    (f_lo, f_hi), (a_lo, a_hi) = config.frequency_bounds_hz, config.amplitude_bounds_deg
    lo = np.array([f_lo, a_lo])
    span = np.array([f_hi - f_lo, a_hi - a_lo])
    safe = np.where(span > 0, span, 1.0)

    def unit(x: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.where(span > 0, (x - lo) / safe, 0.5)

    x = np.array([[t.frequency_hz, t.amplitude_deg] for t in done])
    y = np.array([float(t.objective) for t in done])  # type: ignore[arg-type]
    model, _seconds = gp.fit(unit(x), y)
    f = np.linspace(f_lo, f_hi, n)
    a = np.linspace(a_lo, a_hi, n) if a_hi > a_lo else np.array([a_lo])
    ff, aa = np.meshgrid(f, a)
    grid = unit(np.stack([ff.ravel(), aa.ravel()], axis=1))
    import torch

    with torch.no_grad():
        post = model.posterior(torch.as_tensor(grid, dtype=torch.float64))
        mean = post.mean.reshape(-1).numpy()
        std = post.variance.clamp_min(0).sqrt().reshape(-1).numpy()
    return {
        "frequency_hz": ff,
        "amplitude_deg": aa,
        "mean": mean.reshape(ff.shape),
        "std": std.reshape(ff.shape),
        "trials_f": x[:, 0],
        "trials_a": x[:, 1],
        "trials_y": y,
        "trials_index": np.array([t.index for t in done]),
    }


def _centerlines(coords: NDArray[np.float64], model: str, length_m: float, base: Any) -> Any:
    from estimators.shape import affine_centerline, polynomial_centerline

    s = np.linspace(0.0, 1.0, 41)
    if model == "polynomial":
        return polynomial_centerline(coords, s, length_m, base)
    return affine_centerline(coords, s, length_m, base)


def cycle_centerlines(
    blobs: dict[str, NDArray[Any]], frequency_hz: float, length_m: float, n: int = 12
) -> dict[str, Any] | None:
    """Centerlines (mm) at ``n`` instants of the last cycle of a trial's stored shape, with
    the twin's true ones at the nearest instants when stored; None without a shape."""
    coords = blobs.get("shape.coords")
    if coords is None or coords.shape[0] == 0:
        return None
    meta: dict[str, Any] = {}
    if "shape.meta" in blobs:
        meta = json.loads(blobs["shape.meta"].tobytes().decode())
    st = blobs.get("shape.t_s", np.arange(coords.shape[0], dtype=np.float64))
    base = blobs.get("shape.base_angle_rad", np.zeros(coords.shape[0]))
    model = str(meta.get("model", "affine"))
    length = float(meta.get("length_m", length_m))
    picks = _one_cycle(st, frequency_hz, n)
    estimated = _centerlines(coords[picks], model, length, base[picks]) * 1000.0
    truth = None
    if "truth.q" in blobs and "truth.t_s" in blobs:
        tt = blobs["truth.t_s"]
        near = [int(np.argmin(np.abs(tt - st[p]))) for p in picks]
        tbase = blobs.get("truth.base_angle_rad", np.zeros(tt.shape[0]))
        truth = _centerlines(blobs["truth.q"][near], "affine", length, tbase[near]) * 1000.0
    return {"model": model, "t_s": st[picks], "estimated_mm": estimated, "truth_mm": truth}


def _one_cycle(t_s: NDArray[np.float64], frequency_hz: float, n: int) -> NDArray[np.int64]:
    """Indices of ``n`` instants spread over the last whole cycle of the series."""
    period = 1.0 / frequency_hz
    start = max(float(t_s[-1]) - period, float(t_s[0]))
    targets = np.linspace(start, float(t_s[-1]), n, endpoint=False)
    return np.unique(np.clip(np.searchsorted(t_s, targets), 0, t_s.size - 1))
