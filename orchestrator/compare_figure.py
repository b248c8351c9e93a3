"""The figure of ``tentacle results compare``: best so far, regret, Fig. 5 overlaid.

(a) best measured objective so far against trials run, one step line per campaign; (b) on
the twin, the simple regret on a log axis; (c-e) Fig. 5's panels with every campaign's
trials, colour by campaign and marker by amplitude. Values in the objective's display unit.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from orchestrator.figure_style import COLOURS, MARKERS, FigureOptions, panel_letter, pyplot, save
from orchestrator.metric_registry import metric as registry_metric
from orchestrator.number_format import num

DASHES = ("-", (0, (4, 2)), (0, (1, 1.5)), (0, (6, 2, 1, 2)))


def plot_comparison(
    doc: dict[str, Any], runs: Sequence[Any], path: Path, options: FigureOptions
) -> Path:
    from matplotlib.lines import Line2D

    from orchestrator.report_figures import STACK_BELOW_IN, draw_fig5, label_fig5
    from orchestrator.reports import fig5_series

    plt = pyplot()
    m = registry_metric(doc["objective"]["metric"])
    unit = f" ({m.display_unit})" if m.display_unit else ""
    with_regret = any(t["regret"] is not None for c in doc["campaigns"] for t in c["trials"])
    top = ["best"] * 6 if not with_regret else ["best"] * 3 + ["regret"] * 3
    mosaic = [top, ["c", "c", "d", "d", "e", "e"]]
    height = 0.62 * options.width_in + 0.5
    if options.width_in < STACK_BELOW_IN:
        mosaic = [[k] for k in ["best", *(["regret"] if with_regret else []), "c", "d", "e"]]
        height = 0.55 * options.width_in * len(mosaic) + 0.5
    fig, ax = plt.subplot_mosaic(mosaic, figsize=(options.width_in, height), layout="constrained")
    letters = iter("abcdefg")
    handles = []
    for i, c in enumerate(doc["campaigns"]):
        colour = COLOURS[i % len(COLOURS)]
        dash = DASHES[i % len(DASHES)]  # equal curves stay visible on top of each other
        x = [t["trials_run"] for t in c["trials"]]
        best = [m.to_display(t["best_so_far"]) for t in c["trials"]]
        ax["best"].step(x, best, where="post", color=colour, lw=1.2, ls=dash)
        ax["best"].plot(
            x,
            [m.to_display(t["objective"]) for t in c["trials"]],
            ".",
            color=colour,
            ms=2.5,
            alpha=0.5,
        )
        if with_regret:
            regret = np.array([np.nan if t["regret"] is None else t["regret"] for t in c["trials"]])
            shown = np.maximum(regret * m.display_scale, 1e-6)  # 0 regret on a log axis
            ax["regret"].step(x, shown, where="post", color=colour, lw=1.2, ls=dash)
        within = c["trials_to_within"]
        note = f", within {num(doc['tolerance'] * 100, 2)}% after {within}" if within else ""
        handles.append((Line2D([], [], color=colour, lw=1.2, ls=dash), f"{c['label']}{note}"))
    ax["best"].set_xlabel("trials run")
    ax["best"].set_ylabel(f"best {m.label} so far{unit}")
    panel_letter(ax["best"], next(letters))
    if with_regret:
        ax["regret"].set_yscale("log")
        ax["regret"].set_xlabel("trials run")
        ax["regret"].set_ylabel(f"simple regret{unit}")
        panel_letter(ax["regret"], next(letters), "against the twin's true optimum")
    amplitudes: dict[float, str] = {}
    series = []
    for i, r in enumerate(runs):
        for s in fig5_series(r.trials, r.config.f0_hz):
            marker = amplitudes.setdefault(
                s["amplitude_deg"], MARKERS[len(amplitudes) % len(MARKERS)]
            )
            s.update(label="", colour=COLOURS[i % len(COLOURS)], marker=marker)
            s["style"] = "smooth" if s["regular"] else "points"
            series.append(s)
    fig5_axes = [ax["c"], ax["d"], ax["e"]]
    extras = draw_fig5(fig5_axes, series)[len(series) :]
    f0s = {r.config.f0_hz for r in runs}
    label_fig5(fig5_axes, next(iter(f0s)))
    if len(f0s) > 1:
        for axis in fig5_axes:
            axis.set_xlabel("f / f0 (each campaign's own f0)")
    for axis, letter in zip(fig5_axes, letters, strict=False):
        panel_letter(axis, letter)
    for a, marker in amplitudes.items():
        proxy = Line2D([], [], color="0.35", marker=marker, mfc="none", ls="none")
        handles.append((proxy, f"A = {num(a, 3)} deg"))
    artists, labels = zip(*(handles + extras), strict=True)
    fig.legend(
        artists, labels, loc="outside lower center", ncols=2 if len(labels) > 4 else len(labels)
    )
    return save(fig, path, options)
