"""The Pareto front of a campaign with two objectives, drawn in objective space.

Every completed trial is a hollow marker coloured by its amplitude (the shared colour scale),
an infeasible one a grey cross; the trials on the front are joined by the front's staircase
(``orchestrator.reports.pareto``); on the twin, its noise-free front over the campaign's
space (``twin_front``: a sweep of ``Twin.true_metrics``) is a line. Both axes are the
objectives' display units (the metric registry's headers). Only the first two objectives are
drawn.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from orchestrator.reports.figure_style import (
    COLOURS,
    FigureOptions,
    amplitude_colourbar,
    amplitude_scale,
    pyplot,
    save,
)
from orchestrator.trial_state import TrialStatus

if TYPE_CHECKING:
    from orchestrator.config import CampaignConfig
    from orchestrator.reports.pareto import ParetoReport
    from orchestrator.store import TrialRecord

# The twin's front: this many frequencies at each of up to four amplitudes of the space.
FRONT_FREQUENCIES = 16
FAST_WAVE: dict[str, Any] = {"warmup_cycles": 1, "measured_cycles": 3, "sample_rate_hz": 200.0}


def twin_front(config: CampaignConfig, report: ParetoReport) -> np.ndarray | None:
    """The twin's noise-free front of the first two objectives (SI, ``(n, 2)``, sorted by
    the first), or None when the rig is no twin preset."""
    from drivers.sim.twin import Twin
    from orchestrator.reports.compare import twin_preset

    preset = twin_preset(config)
    if preset is None:
        return None
    twin = Twin.from_preset(preset)
    f_lo, f_hi = config.frequency_bounds_hz
    axis = config.search_space.amplitude_deg
    a_lo, a_hi = config.amplitude_bounds_deg
    amplitudes = sorted(axis.values)[-4:] if axis.values is not None else np.linspace(a_lo, a_hi, 4)
    keys = [{"thrust": "thrust_mean"}.get(m.name, m.name) for m in report.metrics[:2]]
    max_speed = config.rig.limits.max_speed_deg_s
    rows = []
    for a in amplitudes:
        for f in np.linspace(f_lo, f_hi, FRONT_FREQUENCIES):
            if 4.0 * float(a) * float(f) > max_speed:
                continue
            m = twin.true_metrics(float(f), math.radians(float(a)), **FAST_WAVE)
            rows.append([m[k] for k in keys])
    if not rows:
        return None
    y = np.asarray(rows, dtype=np.float64)
    return _front(y, report.maximize[:2])


def _front(y: np.ndarray, maximize: Sequence[bool]) -> np.ndarray:
    """The non-dominated rows of ``y`` (each column in its own sense), sorted by column 0."""
    signed = y * np.where(np.asarray(maximize), 1.0, -1.0)
    keep = [
        not np.any(np.all(signed >= row, axis=1) & np.any(signed > row, axis=1)) for row in signed
    ]
    front = y[np.asarray(keep)]
    return front[np.argsort(front[:, 0])]


def pareto_figure(
    trials: Sequence[TrialRecord],
    report: ParetoReport,
    options: FigureOptions,
    true_front: np.ndarray | None = None,
) -> Any:
    """The trials in the plane of the first two objectives, the front, the twin's front."""
    plt = pyplot()
    mx, my = report.metrics[0], report.metrics[1]
    done = [t for t in trials if t.status == TrialStatus.COMPLETED and t.excluded is None]
    bad = set(report.infeasible)
    ok = [t for t in done if t.index not in bad]
    fig, ax = plt.subplots(figsize=(options.width_in, options.width_in * 0.7), layout="constrained")
    scale = amplitude_scale(np.array([t.amplitude_deg for t in ok] or [0.0]))
    if ok:
        ax.scatter(
            [mx.to_display(getattr(t, mx.column)) for t in ok],
            [my.to_display(getattr(t, my.column)) for t in ok],
            facecolors="none",
            edgecolors=[scale.to_rgba(t.amplitude_deg) for t in ok],
            label="trial",
        )
    off = [t for t in done if t.index in bad]
    if off:
        ax.scatter(
            [mx.to_display(getattr(t, mx.column)) for t in off],
            [my.to_display(getattr(t, my.column)) for t in off],
            marker="x",
            color="0.6",
            label="infeasible",
        )
    if report.front:
        pts = sorted((getattr(t, mx.column), getattr(t, my.column)) for t in report.front)
        ax.step(
            [mx.to_display(p[0]) for p in pts],
            [my.to_display(p[1]) for p in pts],
            where="post" if report.maximize[0] != report.maximize[1] else "pre",
            color=COLOURS[0],
            label="Pareto front",
        )
    if true_front is not None:
        ax.plot(
            mx.to_display(true_front[:, 0]),  # type: ignore[arg-type]
            my.to_display(true_front[:, 1]),  # type: ignore[arg-type]
            color=COLOURS[1],
            linestyle="--",
            label="twin's true front",
        )
    ax.set_xlabel(mx.header)
    ax.set_ylabel(my.header)
    if ok:
        amplitude_colourbar(fig, scale, [ax])
    if done or true_front is not None:
        fig.legend(loc="outside lower center", ncols=2, frameon=False)
    else:
        ax.text(0.5, 0.5, "no completed trials", ha="center", transform=ax.transAxes)
    return fig


def plot_pareto(
    trials: Sequence[TrialRecord],
    config: CampaignConfig,
    path: Path,
    options: FigureOptions,
) -> Path | None:
    """The Pareto figure to ``path``; None for a campaign with fewer than two objectives."""
    from orchestrator.reports.pareto import pareto_report

    if not config.objectives or len(config.objectives) < 2:
        return None
    report = pareto_report(config, trials)
    return save(pareto_figure(trials, report, options, twin_front(config, report)), path, options)
