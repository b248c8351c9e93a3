"""Figures of a campaign: the paper's Fig. 5, the GP posterior, one trial's traces and shapes.

- ``fig5.png``: thrust (points and a moving average of k = 3, as the paper smooths the noisy
  load cell), tip deflection and TWI against f/f0, one series per amplitude.
- ``fig5d.png``: the first standing and traveling COD modes of the lowest- and the
  highest-TWI trial (``orchestrator.report_modes``).
- ``posterior.png``: the GP posterior mean and standard deviation of the objective over
  (f, A), refitted on the completed trials with the optimiser's own model
  (``orchestrator.optimiser.model.fit``), with the trials drawn on it.
- ``trial-<k>.png``: for one trial, the three pressure traces and the servo angle over time,
  and the reconstructed centerlines (``estimators.shape``) over one steady-state cycle, with
  the twin's true shapes dashed when they were stored.

matplotlib (Agg) and torch are imported inside the functions: importing this module is cheap.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:
    from orchestrator.config import CampaignConfig
    from orchestrator.store import CampaignRecord, Store, TrialRecord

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
    return [t for t in trials if t.status == "completed"]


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


def fig5_series(trials: Sequence[TrialRecord], f0_hz: float) -> list[dict[str, Any]]:
    """Per amplitude group, sorted by f/f0: ratio, thrust, its k=3 average, tip, TWI."""
    done = _completed(trials)
    if not done:
        return []
    groups = amplitude_groups([t.amplitude_deg for t in done])
    out = []
    for g in np.unique(groups):
        members = sorted(
            (t for t, gi in zip(done, groups, strict=True) if gi == g),
            key=lambda t: t.frequency_hz,
        )
        ratio = np.array([t.frequency_hz / f0_hz for t in members])
        thrust = np.array([np.nan if t.thrust_mean_n is None else t.thrust_mean_n for t in members])
        finite = np.isfinite(thrust)
        smooth = np.full_like(thrust, np.nan)
        if finite.any():
            smooth[finite] = moving_average(thrust[finite], 3)
        out.append(
            {
                "amplitude_deg": float(g),
                "ratio": ratio,
                "thrust_n": thrust,
                "thrust_smooth_n": smooth,
                "tip_deflection_deg": np.array(
                    [
                        np.nan
                        if t.tip_deflection_rad is None
                        else math.degrees(t.tip_deflection_rad)
                        for t in members
                    ]
                ),
                "twi": np.array([np.nan if t.twi is None else t.twi for t in members]),
            }
        )
    return out


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_fig5(trials: Sequence[TrialRecord], f0_hz: float, path: Path, title: str = "") -> Path:
    plt = _pyplot()
    series = fig5_series(trials, f0_hz)
    fig, axes = plt.subplots(1, 3, figsize=(13, 4), constrained_layout=True)
    for s in series:
        label = f"A = {s['amplitude_deg']:g} deg"
        (line,) = axes[0].plot(s["ratio"], s["thrust_smooth_n"], "-", label=label)
        axes[0].plot(s["ratio"], s["thrust_n"], "o", color=line.get_color(), alpha=0.4)
        axes[1].plot(s["ratio"], s["tip_deflection_deg"], "o-", color=line.get_color())
        axes[2].plot(s["ratio"], s["twi"], "o-", color=line.get_color(), label=label)
    labels = ("thrust (N), moving average k = 3", "tip deflection (deg)", "TWI")
    for ax, ylabel, letter in zip(axes, labels, "abc", strict=True):
        ax.set_xlabel("f / f0")
        ax.set_ylabel(ylabel)
        ax.set_title(f"({letter})")
        ax.grid(alpha=0.3)
    if series:
        axes[2].legend()
    else:
        for ax in axes:
            ax.text(0.5, 0.5, "no completed trials", ha="center", transform=ax.transAxes)
    fig.suptitle(title or "Thrust, tip deflection and TWI against f/f0 (paper Fig. 5)")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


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


def plot_posterior(
    trials: Sequence[TrialRecord], config: CampaignConfig, path: Path
) -> Path | None:
    post = posterior_grid(trials, config)
    if post is None:
        return None
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5), constrained_layout=True)
    metric = config.objective.metric
    for ax, key, title in (
        (axes[0], "mean", f"posterior mean of {metric}"),
        (axes[1], "std", "posterior standard deviation"),
    ):
        if post["frequency_hz"].shape[0] > 1:
            cs = ax.contourf(post["frequency_hz"], post["amplitude_deg"], post[key], levels=20)
            fig.colorbar(cs, ax=ax)
        else:
            ax.plot(post["frequency_hz"][0], post[key][0])
        ax.scatter(post["trials_f"], post["trials_a"], c="white", edgecolors="black", s=30)
        marks = zip(post["trials_index"], post["trials_f"], post["trials_a"], strict=True)
        for k, fx, ay in marks:
            ax.annotate(str(k), (fx, ay), textcoords="offset points", xytext=(3, 3), fontsize=7)
        ax.set_xlabel("f (Hz)")
        ax.set_ylabel("A (deg)")
        ax.set_title(title)
    fig.suptitle(f"GP of the objective over (f, A), refitted on {len(post['trials_y'])} trials")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _centerlines(coords: NDArray[np.float64], model: str, length_m: float, base: Any) -> Any:
    from estimators.shape import affine_centerline, polynomial_centerline

    s = np.linspace(0.0, 1.0, 41)
    if model == "polynomial":
        return polynomial_centerline(coords, s, length_m, base)
    return affine_centerline(coords, s, length_m, base)


def plot_trial(store: Store, trial: TrialRecord, path: Path, length_m: float) -> Path | None:
    """Pressure traces, servo angle and reconstructed shapes of one trial (needs its blobs)."""
    blobs = store.blobs(trial.id)
    if "recording.t_s" not in blobs:
        return None
    plt = _pyplot()
    t = blobs["recording.t_s"]
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.5), constrained_layout=True)
    ax = axes[0]
    pressure = blobs.get("recording.pressure_kpa")
    if pressure is not None:
        for j in range(pressure.shape[1]):
            ax.plot(t, pressure[:, j] - np.median(pressure[:, j]), lw=0.8, label=f"p{j + 1}")
    ax.set_xlabel("device time (s)")
    ax.set_ylabel("pressure - median (kPa)")
    ax.legend(loc="upper left")
    if "recording.measured_angle_rad" in blobs:
        twin = ax.twinx()
        twin.plot(t, np.degrees(blobs["recording.measured_angle_rad"]), "k-", lw=0.6, alpha=0.5)
        twin.set_ylabel("servo angle (deg)")
    ax.set_title(f"trial {trial.index}: {trial.frequency_hz:.3g} Hz, {trial.amplitude_deg:.3g} deg")
    ax = axes[1]
    shapes = cycle_centerlines(blobs, trial.frequency_hz, length_m)
    if shapes is not None:
        cmap = plt.get_cmap("viridis")
        pts = shapes["estimated_mm"]
        for i, line in enumerate(pts):
            ax.plot(line[:, 0], line[:, 1], color=cmap(i / max(len(pts) - 1, 1)), lw=1.2)
        if shapes["truth_mm"] is not None:
            for line in shapes["truth_mm"]:
                ax.plot(line[:, 0], line[:, 1], "k--", lw=0.6, alpha=0.6)
            ax.plot([], [], "k--", lw=0.6, label="twin's true shape")
            ax.legend(loc="lower left")
        ax.set_title(f"reconstructed centerlines over one cycle ({shapes['model']})")
    else:
        ax.text(0.5, 0.5, "no stored shape", ha="center", transform=ax.transAxes)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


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


def write_all(
    store: Store, record: CampaignRecord, out: Path, trial_index: int | None = None
) -> list[Path]:
    """All figures of a campaign into ``out`` (created); the paths written."""
    from orchestrator.config import config_from_stored
    from orchestrator.errors import UserInputError
    from orchestrator.store.views import best_trial

    config = config_from_stored(record.yaml_text, f"campaign {record.name!r} (stored)")
    trials = store.trials(record.id)
    out.mkdir(parents=True, exist_ok=True)
    written = [plot_fig5(trials, config.f0_hz, out / "fig5.png", f"{record.name}: Fig. 5")]
    from orchestrator.report_modes import plot_modes

    modes = plot_modes(store, trials, config, out / "fig5d.png")
    if modes is not None:
        written.append(modes)
    post = plot_posterior(trials, config, out / "posterior.png")
    if post is not None:
        written.append(post)
    if trial_index is not None:
        chosen = store.trial_by_index(record.id, trial_index)
        if chosen is None:
            raise UserInputError(f"--trial: campaign {record.name!r} has no trial {trial_index}")
    else:
        chosen = best_trial(trials, config.objective.direction)
    if chosen is not None:
        path = plot_trial(store, chosen, out / f"trial-{chosen.index}.png", config.length_m)
        if path is not None:
            written.append(path)
    return written
