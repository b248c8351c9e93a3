"""The figure of ``tentacle results compare``: best so far, regret, Fig. 5 overlaid.

(a) best measured objective so far against trials run, one step line per campaign; (b) on
the twin, the simple regret on a log axis: solid, that of the truly best trial so far (it
never rises); thin and dotted, that of the best *measured* trial (it rises where noise made
a truly worse trial look best); (c-e) Fig. 5's panels with every campaign's trials, marker
and line style by campaign, colour by amplitude on one colour scale (a colour bar in deg).
Values in the objective's display unit.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from orchestrator.console.number_format import num
from orchestrator.metric_registry import metric as registry_metric
from orchestrator.reports.figure_style import (
    MARKERS,
    FigureOptions,
    amplitude_colourbar,
    amplitude_scale,
    panel_letter,
    pyplot,
    save,
)

DASHES = ("-", (0, (4, 2)), (0, (1, 1.5)), (0, (6, 2, 1, 2)))
LINE = "0.2"  # the campaigns' lines are told apart by dash and marker, not by colour
REGRET_FLOOR = 1e-6  # a regret of 0 on a log axis


def plot_comparison(
    doc: dict[str, Any], runs: Sequence[Any], path: Path, options: FigureOptions
) -> Path:
    return save(comparison_figure(doc, runs, options), path, options)


def comparison_figure(doc: dict[str, Any], runs: Sequence[Any], options: FigureOptions) -> Any:
    """The comparison's figure (``doc``: ``compare.comparison``'s document)."""
    from orchestrator.reports.figures import STACK_BELOW_IN

    plt = pyplot()
    with_regret = any(t["regret"] is not None for c in doc["campaigns"] for t in c["trials"])
    top = ["best"] * 6 if not with_regret else ["best"] * 3 + ["regret"] * 3
    mosaic = [top, ["c", "c", "d", "d", "e", "e"]]
    height = 0.62 * options.width_in + 0.9
    if options.width_in < STACK_BELOW_IN:
        mosaic = [[k] for k in ["best", *(["regret"] if with_regret else []), "c", "d", "e"]]
        height = 0.55 * options.width_in * len(mosaic) + 1.2
    fig, ax = plt.subplot_mosaic(mosaic, figsize=(options.width_in, height), layout="constrained")
    letters = iter("abcdefg")
    handles = _draw_progress(ax, doc, with_regret)
    panel_letter(ax["best"], next(letters), "best so far")
    if with_regret:
        panel_letter(ax["regret"], next(letters), "simple regret")
    fig5_axes = [ax["c"], ax["d"], ax["e"]]
    extras = _draw_fig5(fig, fig5_axes, runs)
    for axis, letter in zip(fig5_axes, letters, strict=False):
        panel_letter(axis, letter)
    artists, labels = zip(*(handles + extras), strict=True)
    fig.legend(artists, labels, loc="outside lower center", ncols=1 if len(labels) > 3 else 2)
    return fig


def _draw_progress(ax: Any, doc: dict[str, Any], with_regret: bool) -> list[tuple[Any, str]]:
    """Panels best so far and (on the twin) regret; a legend entry per campaign."""
    from matplotlib.lines import Line2D

    m = registry_metric(doc["objective"]["metric"])
    unit = f" ({m.display_unit})" if m.display_unit else ""
    handles = []
    for i, c in enumerate(doc["campaigns"]):
        dash, marker = DASHES[i % len(DASHES)], MARKERS[i % len(MARKERS)]
        x = [t["trials_run"] for t in c["trials"]]
        best = [m.to_display(t["best_so_far"]) for t in c["trials"]]
        ax["best"].step(x, best, where="post", color=LINE, lw=1.2, ls=dash)
        own = [m.to_display(t["objective"]) for t in c["trials"]]
        ax["best"].scatter(x, own, s=6, marker=marker, color=LINE, alpha=0.5, zorder=3)
        if with_regret:
            _draw_regret(ax["regret"], x, c, m.display_scale, (dash, marker))
        within = c["trials_to_within"]
        note = f", within {num(doc['tolerance'] * 100, 2)}% after {within}" if within else ""
        proxy = Line2D([], [], color=LINE, lw=1.2, ls=dash, marker=marker, mfc="none")
        handles.append((proxy, f"{c['label']}{note}"))
    ax["best"].set_xlabel("trials run")
    ax["best"].set_ylabel(f"{m.label}{unit}")
    if with_regret:
        ax["regret"].set_yscale("log")
        ax["regret"].set_xlabel("trials run")
        ax["regret"].set_ylabel(f"regret{unit}")
        handles.append((Line2D([], [], color=LINE, lw=1.2), "regret: truly best trial so far"))
        thin = Line2D([], [], color=LINE, lw=0.7, ls=":")
        handles.append((thin, "regret: best measured trial (true value)"))
    return handles


def _draw_regret(axis: Any, x: list[int], c: dict[str, Any], scale: float, look: Any) -> None:
    """One campaign's two regret curves (display unit, floored for the log axis); ``look``:
    the campaign's (dash, marker), the dotted curve told apart by the marker."""
    dash, marker = look

    def shown(key: str) -> Any:
        values = np.array([np.nan if t[key] is None else t[key] for t in c["trials"]])
        return np.maximum(values * scale, REGRET_FLOOR)

    axis.step(x, shown("true_best_regret"), where="post", color=LINE, lw=1.2, ls=dash)
    dotted = {"lw": 0.7, "ls": ":", "alpha": 0.8, "marker": marker, "ms": 2.5, "mfc": "none"}
    axis.step(x, shown("regret"), where="post", color=LINE, **dotted)


def _draw_fig5(fig: Any, axes: list[Any], runs: Sequence[Any]) -> list[tuple[Any, str]]:
    """Fig. 5's panels of every campaign: marker by campaign, colour by amplitude."""
    from orchestrator.reports.figures import draw_fig5, label_fig5
    from orchestrator.reports.write import fig5_series

    series = []
    for i, r in enumerate(runs):
        for s in fig5_series(r.trials, r.config.f0_hz):
            s.update(label="", marker=MARKERS[i % len(MARKERS)])
            s["style"] = "smooth" if s["regular"] else "points"
            series.append(s)
    scale = amplitude_scale(np.concatenate([s["amplitudes_deg"] for s in series] or [[]]))
    extras = draw_fig5(axes, series, scale)
    f0s = {r.config.f0_hz for r in runs}
    label_fig5(axes, next(iter(f0s)))
    if len(f0s) > 1:
        for axis in axes:
            axis.set_xlabel("f / f0 (each campaign's own f0)")
    if series:
        amplitude_colourbar(fig, scale, axes)
    return extras
