"""Drawing the campaign figures: Fig. 5, the GP posterior and one trial, in the shared style.

The data come from ``orchestrator.reports.write`` (shared with the dashboard); the look, sizes and
file formats from ``orchestrator.reports.figure_style``; labels and display units from the metric
registry. What each figure shows and why is in docs/figures.md.

- Fig. 5: thrust, tip deflection and TWI against f/f0 (f0 stated on the axis). An optimiser's
  samples are irregular, so they are drawn as points, the thrust with error bars of its
  stored spread (±1 s.d. of the thrust signal over the measured cycles); only a regular
  sweep gets the paper's k = 3 moving average, and the twin's noise-free truth a line.
  Markers are hollow so that near-duplicate trials stay visible, and each cluster of them
  is marked "x n". Each marker's colour is its trial's amplitude on one colour scale (a
  colour bar in deg): a continuous setting is never binned into marker shapes. One legend
  for all panels, outside the axes.
- Posterior: mean and s.d. of the objective over (f/f0, A), in the objective's display
  unit on labelled colourbars; trials marked (never clipped at the edges), numbered once per
  cluster of nearby trials, their labels turned toward the inside of the panel.
- Both mark the best observed trial (a ring, the best measured value) and the best by the
  model (a star: the GP's best posterior mean over the space, with its 95 % credible
  interval on Fig. 5's objective panel), named in the legend (``best``, from
  ``orchestrator.reports.best_by_model``; not drawn when it is None).
- Trial: pressure traces and servo angle against time (one legend for both axes, below the
  panel), and the reconstructed centerlines over one cycle coloured by phase (with a
  colourbar), at equal scale on limits fitted to the shapes.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from orchestrator.console.number_format import num
from orchestrator.metric_registry import AMPLITUDE, THRUST, TIP_DEFLECTION, TWI, metric
from orchestrator.reports.figure_style import (
    COLOURS,
    MARKERS,
    FigureOptions,
    amplitude_colourbar,
    amplitude_scale,
    panel_letter,
    pyplot,
    save,
    sequential_cmap,
    suptitle,
)
from orchestrator.reports.write import near_duplicates

if TYPE_CHECKING:
    from orchestrator.config import CampaignConfig
    from orchestrator.store import Store, TrialRecord

FIG5_KEYS = ("thrust_n", "tip_deflection_deg", "twi")
# Widths below this stack the panels of a figure (a single journal column).
STACK_BELOW_IN = 5.0


def ratio_label(f0_hz: float) -> str:
    return f"f / f0 (f0 = {num(f0_hz, 3)} Hz)"


def panels(plt: Any, options: FigureOptions, n: int, panel_aspect: float = 0.78) -> tuple:
    """(figure, axes) of ``n`` panels side by side, or stacked at a single column's width."""
    stacked = options.width_in < STACK_BELOW_IN
    rows, cols = (n, 1) if stacked else (1, n)
    panel_w = options.width_in / cols
    if stacked:
        panel_aspect *= 0.75  # a column's panels: wide and flat
    height = rows * panel_w * panel_aspect + 0.45  # the legend's band
    fig, axes = plt.subplots(
        rows, cols, figsize=(options.width_in, height), layout="constrained", squeeze=False
    )
    return fig, list(axes.ravel())


def draw_fig5(
    axes: Sequence[Any], series: Sequence[dict[str, Any]], scale: Any = None
) -> list[tuple[Any, str]]:
    """Draw Fig. 5's three panels; (handle, label) pairs for one shared legend.

    Each series: ``ratio`` and the ``FIG5_KEYS`` arrays, optional ``label`` (a legend
    entry), ``colour``, ``marker``, ``thrust_std_n``, ``amplitudes_deg`` (one a point: with
    ``scale``, the amplitude colour scale, each point takes its amplitude's colour) and
    ``style``: ``points`` (irregular samples), ``smooth`` (a regular sweep: points and the
    k = 3 average of the thrust) or ``line`` (noise-free truth).
    """
    from matplotlib.lines import Line2D

    handles: list[tuple[Any, str]] = []
    styles = set()
    with_spread = False
    for i, s in enumerate(series):
        colour = s.get("colour", COLOURS[i % len(COLOURS)])
        marker = s.get("marker", MARKERS[0])
        style = s.get("style", "points")
        styles.add(style)
        x = np.asarray(s["ratio"], dtype=float)
        colours: Any = [colour] * x.size
        if scale is not None and "amplitudes_deg" in s:
            colours = scale.to_rgba(np.asarray(s["amplitudes_deg"], dtype=float))
            colour = scale.to_rgba(float(np.mean(s["amplitudes_deg"])))
        for ax, key in zip(axes, FIG5_KEYS, strict=True):
            y = np.asarray(s[key], dtype=float)
            if style == "line":
                ax.plot(x, y, "-", color=colour, marker=marker, ms=2.2, lw=1.0)
                continue
            spread = s.get("thrust_std_n") if key == "thrust_n" else None
            if spread is not None and np.isfinite(np.asarray(spread, dtype=float)).any():
                with_spread = True
                half = np.asarray(spread, dtype=float)
                ax.vlines(x, y - half, y + half, colors=colours, alpha=0.45, lw=0.6)
            # Hollow markers: trials at (nearly) one setting stay visible through each other.
            ax.scatter(x, y, s=16, marker=marker, facecolors="none", edgecolors=colours)
            ax.collections[-1].set(linewidths=0.8, clip_on=False, zorder=3)
            if style == "smooth" and key == "thrust_n":
                ax.plot(x, s["thrust_smooth_n"], "-", color=colour, lw=1.0)
            _mark_duplicates(ax, x, y, "0.3" if scale is not None else colour)
        if not s.get("label"):
            continue
        if style == "line":
            handle = Line2D([], [], color=colour, marker=marker, ms=2.2, lw=1.0)
        else:
            handle = Line2D([], [], color=colour, marker=marker, mfc="none", ls="none")
        handles.append((handle, s["label"]))
    if "smooth" in styles:
        handles.append((Line2D([], [], color="0.3", lw=1.0), "k = 3 moving average"))
    if with_spread:
        bar = Line2D([], [], color="0.3", marker="|", ms=7, ls="none", alpha=0.6)
        handles.append((bar, "thrust ±1 s.d. over the cycles"))
    return handles


def _mark_duplicates(ax: Any, x: Any, y: Any, colour: str) -> None:
    """``x n`` above each cluster of n >= 2 trials at (nearly) the same setting."""
    order = np.argsort(x, kind="stable")
    xs, ys = x[order], y[order]
    ids = near_duplicates(xs)
    for cluster in np.unique(ids):
        members = ids == cluster
        if members.sum() < 2 or not np.isfinite(ys[members]).any():
            continue
        ax.annotate(
            f"x{int(members.sum())}",
            (float(xs[members].mean()), float(np.nanmax(ys[members]))),
            xytext=(0, 4),
            textcoords="offset points",
            ha="center",
            fontsize=6,
            color=colour,
        )


def label_fig5(axes: Sequence[Any], f0_hz: float, twi_label: str = TWI.header) -> None:
    for ax, ylabel, letter in zip(
        axes, (THRUST.header, TIP_DEFLECTION.header, twi_label), "abc", strict=True
    ):
        ax.set_xlabel(ratio_label(f0_hz))
        ax.set_ylabel(ylabel)
        panel_letter(ax, letter)


def shared_legend(fig: Any, handles: list[tuple[Any, str]]) -> None:
    if handles:
        artists, labels = zip(*handles, strict=True)
        # Below the panels: never over the data, and clear of a title above.
        fig.legend(artists, labels, loc="outside lower center", ncols=min(len(labels), 4))


# Fig. 5's panel for each objective metric (its display unit is the panel's).
FIG5_PANEL = {"thrust_mean": 0, "tip_deflection": 1, "twi": 2}
BEST_COLOUR = COLOURS[3]


def _best_handles() -> list[tuple[Any, str]]:
    from matplotlib.lines import Line2D

    ring = Line2D([], [], ls="none", marker="o", ms=8, mfc="none", mec=BEST_COLOUR, mew=1.4)
    star = Line2D([], [], ls="none", marker="*", ms=10, mfc=BEST_COLOUR, mec="black", mew=0.5)
    return [(ring, "best observed"), (star, "best by the model")]


def _star(ax: Any, x: float, y: float) -> None:
    ax.scatter(
        [x], [y], s=90, marker="*", c=BEST_COLOUR, edgecolors="black", linewidths=0.5, zorder=6
    )
    ax.collections[-1].set_clip_on(False)


def _ring(ax: Any, x: float, y: float) -> None:
    ax.scatter([x], [y], s=70, marker="o", facecolors="none", edgecolors=BEST_COLOUR, zorder=6)
    ax.collections[-1].set(linewidths=1.4, clip_on=False)


def mark_best_fig5(
    axes: Sequence[Any], best: dict[str, Any], config: CampaignConfig
) -> list[tuple[Any, str]]:
    """The best observed trial and the best by the model (with its credible interval) on
    the objective's panel of Fig. 5; legend handles (none for another objective)."""
    panel = FIG5_PANEL.get(config.objective.metric)
    if panel is None:
        return []
    ax, scale = axes[panel], metric(config.objective.metric).display_scale
    model, measured = best["model"], best["measured"]
    x = model["frequency_hz"] / config.f0_hz
    y = model["posterior_mean"] * scale
    low, high = model["ci_low"] * scale, model["ci_high"] * scale
    ax.vlines([x], [low], [high], colors=BEST_COLOUR, lw=1.0, zorder=5)
    _star(ax, x, y)
    _ring(ax, measured["frequency_hz"] / config.f0_hz, measured["objective"] * scale)
    return _best_handles()


def mark_best_posterior(axes: Sequence[Any], best: dict[str, Any], f0_hz: float) -> None:
    """The best observed trial and the best by the model over the posterior's panels."""
    model, measured = best["model"], best["measured"]
    deg = AMPLITUDE.display_scale
    for ax in axes:
        _star(ax, model["frequency_hz"] / f0_hz, model["amplitude_rad"] * deg)
        _ring(ax, measured["frequency_hz"] / f0_hz, measured["amplitude_rad"] * deg)


def fig5_figure(
    trials: Sequence[TrialRecord],
    f0_hz: float,
    options: FigureOptions,
    best: dict[str, Any] | None = None,
    config: CampaignConfig | None = None,
) -> Any:
    """Fig. 5 of a campaign (panels a-c), the amplitude on a colour scale; with ``best``
    and ``config``, the best observed trial and the best by the model marked."""
    from orchestrator.reports.write import fig5_series

    plt = pyplot()
    series = fig5_series(trials, f0_hz)
    for s in series:
        s["style"] = "smooth" if s["regular"] else "points"
    scale = amplitude_scale(np.concatenate([s["amplitudes_deg"] for s in series] or [[]]))
    fig, axes = panels(plt, options, 3)
    handles = draw_fig5(axes, series, scale)
    if best is not None and config is not None:
        handles += mark_best_fig5(axes, best, config)
    shared_legend(fig, handles)
    label_fig5(axes, f0_hz)
    if series:
        amplitude_colourbar(fig, scale, axes)
    else:
        for ax in axes:
            ax.text(0.5, 0.5, "no completed trials", ha="center", transform=ax.transAxes)
    return fig


def plot_fig5(
    trials: Sequence[TrialRecord],
    f0_hz: float,
    path: Path,
    options: FigureOptions,
    best: dict[str, Any] | None = None,
    config: CampaignConfig | None = None,
) -> Path:
    """Fig. 5 of a campaign (panels a-c) to ``path``."""
    return save(fig5_figure(trials, f0_hz, options, best, config), path, options)


def plot_posterior(
    trials: Sequence[TrialRecord],
    config: CampaignConfig,
    path: Path,
    options: FigureOptions,
    best: dict[str, Any] | None = None,
) -> Path | None:
    """The GP posterior mean and s.d. of the objective over (f/f0, A); None below 2 trials."""
    fig = posterior_figure(trials, config, options, best)
    return None if fig is None else save(fig, path, options)


def posterior_figure(
    trials: Sequence[TrialRecord],
    config: CampaignConfig,
    options: FigureOptions,
    best: dict[str, Any] | None = None,
) -> Any:
    """The posterior's figure (None below 2 trials); ``best`` marked when given."""
    from orchestrator.reports.write import posterior_grid

    post = posterior_grid(trials, config)
    if post is None:
        return None
    plt = pyplot()
    objective = metric(config.objective.metric)
    unit = f" ({objective.display_unit})" if objective.display_unit else ""
    f0 = config.f0_hz
    fig, axes = panels(plt, options, 2, panel_aspect=0.72)
    x = post["frequency_hz"] / f0
    for ax, key, what, cmap, letter in (
        (axes[0], "mean", "posterior mean", "viridis", "a"),
        (axes[1], "std", "posterior s.d.", "cividis", "b"),
    ):
        values = post[key] * objective.display_scale
        if x.shape[0] > 1:
            cs = ax.contourf(x, post["amplitude_deg"], values, levels=20, cmap=cmap)
            cs.set_edgecolor("face")  # no hairline seams between the levels in a PDF
            bar = fig.colorbar(cs, ax=ax)
            bar.set_label(f"{what}{unit}")  # the suptitle names the objective
        else:
            ax.plot(x[0], values[0])
        _mark_trials(ax, post["trials_f"] / f0, post["trials_a"], post["trials_index"])
        ax.set_xlabel(ratio_label(f0))
        ax.set_ylabel(AMPLITUDE.header)
        ax.grid(False)
        panel_letter(ax, letter)
    if best is not None:
        mark_best_posterior(axes, best, f0)
        shared_legend(fig, _best_handles())
    suptitle(
        fig,
        f"GP posterior of {objective.label}, refitted on {len(post['trials_y'])} completed trials",
    )
    return fig


def label_clusters(x: Any, y: Any, char_width: float = 0.0, gap: float = 0.04) -> list[list[int]]:
    """Trials whose labels would collide, grouped (indices into ``x``/``y``).

    Same row: within 2% of the y span. Along a row, the next trial joins the cluster while
    it lies within ``gap`` of the x span of the last member, or while its label would
    overlap the cluster's (``char_width``: one character's width in x units; labels are
    centred on their cluster).
    """
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    sx = max(float(np.ptp(x)), 1e-9) if x.size else 1.0
    sy = max(float(np.ptp(y)), 1e-9) if y.size else 1.0
    rows = np.round((y - (y.min() if y.size else 0.0)) / (0.02 * sy)).astype(int)
    clusters: list[list[int]] = []
    for row in np.unique(rows):
        members = sorted((int(i) for i in np.flatnonzero(rows == row)), key=lambda i: x[i])
        current = [members[0]]
        for i in members[1:]:
            centre = float(np.mean(x[current]))
            half = 0.5 * char_width * (3 * len(current) + 1)  # "12,13" ~ 3 chars a trial
            if (x[i] - x[current[-1]]) / sx < gap or x[i] - 1.5 * char_width < centre + half:
                current.append(i)
            else:
                clusters.append(current)
                current = [i]
        clusters.append(current)
    return clusters


def _mark_trials(ax: Any, x: Any, y: Any, index: Any) -> None:
    """Trial markers over a posterior (not clipped), one label per cluster of neighbours."""
    ax.scatter(x, y, s=14, c="white", edgecolors="black", linewidths=0.6, zorder=3, clip_on=False)
    fontsize = 5.5
    axes_in = ax.figure.get_figwidth() * ax.get_position().width
    lo, hi = ax.get_xlim()
    char_width = (0.62 * fontsize / 72.0) / max(axes_in, 0.1) * (hi - lo)
    y_mid = (float(np.min(y)) + float(np.max(y))) / 2
    for members in label_clusters(x, y, char_width):
        cx, cy = float(np.mean(x[members])), float(np.mean(y[members]))
        names = ",".join(str(k) for k in sorted(index[members]))
        dy = 5 if cy <= y_mid else -5  # toward the inside, away from the edges and title
        room = 0.5 * char_width * (len(names) + 1)
        ha = "left" if cx - room < lo else "right" if cx + room > hi else "center"
        ax.annotate(
            names,
            (cx, cy),
            xytext=(0, dy),
            textcoords="offset points",
            ha=ha,
            va="bottom" if dy > 0 else "top",
            fontsize=fontsize,
            bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.75},
            zorder=4,
        )


def plot_trial(
    store: Store, trial: TrialRecord, path: Path, length_m: float, options: FigureOptions
) -> Path | None:
    """Pressure traces, servo angle and reconstructed shapes of one trial (needs its blobs)."""
    fig = trial_figure(store, trial, length_m, options)
    return None if fig is None else save(fig, path, options)


def trial_figure(store: Store, trial: TrialRecord, length_m: float, options: FigureOptions) -> Any:
    """One trial's figure (None without a stored recording)."""
    from orchestrator.reports.write import cycle_centerlines

    blobs = store.blobs(trial.id)
    if "recording.t_s" not in blobs:
        return None
    plt = pyplot()
    fig, (ax, shape_ax) = panels(plt, options, 2, panel_aspect=0.8)
    _draw_traces(ax, blobs)
    panel_letter(
        ax,
        "a",
        f"trial {trial.index}: {num(trial.frequency_hz)} Hz, {num(trial.amplitude_deg, 3)} deg",
    )
    shapes = cycle_centerlines(blobs, trial.frequency_hz, length_m)
    if shapes is None:
        shape_ax.text(0.5, 0.5, "no stored shape", ha="center", transform=shape_ax.transAxes)
        panel_letter(shape_ax, "b")
    else:
        _draw_shapes(fig, shape_ax, shapes, trial.frequency_hz)
    return fig


def _draw_traces(ax: Any, blobs: dict[str, Any]) -> None:
    t = blobs["recording.t_s"]
    handles = []
    pressure = blobs.get("recording.pressure_kpa")
    if pressure is not None:
        for j in range(pressure.shape[1]):
            (h,) = ax.plot(t, pressure[:, j] - np.median(pressure[:, j]), lw=0.7)
            handles.append((h, f"p{j + 1}"))
    ax.set_xlabel("device time (s)")
    ax.set_ylabel("pressure - median (kPa)")
    if "recording.measured_angle_rad" in blobs:
        servo = ax.twinx()
        angle = np.degrees(blobs["recording.measured_angle_rad"])
        (h,) = servo.plot(t, angle, color="0.25", lw=0.6, alpha=0.6)
        servo.set_ylabel("servo angle (deg)")
        servo.grid(False)
        servo.spines["right"].set_visible(True)
        handles.append((h, "servo angle (right axis)"))
    if handles:
        artists, labels = zip(*handles, strict=True)
        ncols = len(labels) if ax.figure.get_figwidth() >= STACK_BELOW_IN else 2
        ax.legend(artists, labels, loc="upper center", bbox_to_anchor=(0.5, -0.22), ncols=ncols)


def _draw_shapes(fig: Any, ax: Any, shapes: dict[str, Any], frequency_hz: float) -> None:
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    cmap = sequential_cmap()
    phase = ((shapes["t_s"] - shapes["t_s"][0]) * frequency_hz % 1.0) * 360.0
    pts = shapes["estimated_mm"]
    norm = Normalize(0.0, 360.0)
    for line, ph in zip(pts, phase, strict=True):
        ax.plot(line[:, 0], line[:, 1], color=cmap(norm(ph)), lw=1.0)
    every = [pts]
    if shapes["truth_mm"] is not None:
        for line in shapes["truth_mm"]:
            ax.plot(line[:, 0], line[:, 1], "k--", lw=0.5, alpha=0.6)
        every.append(shapes["truth_mm"])
        ax.plot([], [], "k--", lw=0.5, label="twin's true shape")
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.22))
    bar = fig.colorbar(ScalarMappable(norm, cmap), ax=ax, ticks=[0, 90, 180, 270, 360])
    bar.set_label("phase in the cycle (deg)")
    xy = np.concatenate([np.reshape(p, (-1, 2)) for p in every])
    (x_lo, y_lo), (x_hi, y_hi) = xy.min(axis=0), xy.max(axis=0)
    pad = 0.06 * max(x_hi - x_lo, y_hi - y_lo)
    ax.set_xlim(x_lo - pad, x_hi + pad)
    ax.set_ylim(y_lo - pad, y_hi + pad)
    ax.set_aspect("equal", adjustable="box")  # the limits stay fitted; the box adapts
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    panel_letter(ax, "b", f"centerlines over one cycle ({shapes['model']})")
