"""Drawing the robot's figures, the paper's Figs 6 and 7, in the shared style.

- Fig. 6 (``fig6``, the robot on its rod): (a) the sensorised tentacle's tip deflection from
  the sensors (solid, hollow circles) and from the camera (dashed, squares; on the twin its
  truth), with the sensor's curve scaled onto the camera's range (dotted), against the
  frequency in Hz; (b) the sensor's error against the camera in percent.
- Fig. 7 (``fig7``, swimming free): (a) the tip deflection from the sensors, (b) the swimming
  speed (cm/s), (c) the distance travelled in 15 s at that speed (cm), against the
  frequency in Hz.

Each amplitude is a colour on the amplitude's colour scale (its colour bar, as in Fig. 5); a
sweep's amplitude is a line through its trials, an optimiser's trials hollow points. Where
the servo speed limit cuts a sweep's line short inside the campaign's frequency range (30 deg
beyond 5 Hz on the robot's 600 deg/s servos), a dotted vertical line of the amplitude's colour
marks the limit's frequency. Artists carry a ``gid`` naming what they draw (``sensor``,
``camera``, ``scaled``, ``error``, ``speed``, ``distance``, ``servo-limit``) so that a test
can read the figure's data back. The data come from ``orchestrator.reports.robot_series``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from orchestrator.console.number_format import num
from orchestrator.metric_registry import FREQUENCY, SWIM_SPEED, TIP_DEFLECTION
from orchestrator.reports.figure_style import (
    FigureOptions,
    amplitude_colourbar,
    amplitude_scale,
    panel_letter,
    pyplot,
    save,
)
from orchestrator.reports.figures import STACK_BELOW_IN, panels
from orchestrator.reports.robot_series import DISTANCE_S, robot_figure_name, robot_series

if TYPE_CHECKING:
    from orchestrator.config import CampaignConfig
    from orchestrator.store import TrialRecord

FREQUENCY_LABEL = f"frequency {FREQUENCY.header}"
ERROR_LABEL = "sensor - camera (% of camera)"
SPEED_LABEL = SWIM_SPEED.header
DISTANCE_LABEL = f"distance in {num(DISTANCE_S, 3)} s (cm)"
# (gid, line style, marker) of each curve.
SENSOR = ("sensor", "-", "o")
CAMERA = ("camera", "--", "s")
SCALED = ("scaled", ":", "")
GREY = "0.3"


def _curve(ax: Any, s: dict[str, Any], key: str, how: tuple[str, str, str], scale: Any) -> None:
    """One amplitude's values of ``key``: a line (a sweep) or hollow points."""
    gid, style, marker = how
    x, y = s["frequency_hz"], s[key]
    colour = scale.to_rgba(s["amplitude_deg"])
    if s["regular"]:
        face = "none" if marker else colour
        ax.plot(x, y, ls=style, marker=marker or None, ms=3.5, mfc=face, color=colour, gid=gid)
        ax.lines[-1].set_clip_on(False)
        return
    if not marker:
        return  # a scaled curve through an optimiser's scattered trials means nothing
    edges = scale.to_rgba(np.asarray(s["amplitudes_deg"], dtype=float))
    ax.scatter(x, y, s=16, marker=marker, facecolors="none", edgecolors=edges, gid=gid)
    ax.collections[-1].set(linewidths=0.8, clip_on=False, zorder=3)


def _servo_limits(
    axes: Sequence[Any], series: Sequence[dict[str, Any]], f_hi: float, scale: Any
) -> bool:
    """A dotted vertical line at the servo limit's frequency of each sweep it cuts short."""
    drawn = False
    for s in series:
        if s["regular"] and s["limit_hz"] < f_hi:
            for ax in axes:
                ax.axvline(
                    s["limit_hz"],
                    ls=":",
                    lw=0.8,
                    color=scale.to_rgba(s["amplitude_deg"]),
                    gid="servo-limit",
                )
            drawn = True
    return drawn


def _handles(
    config: CampaignConfig, kinds: Sequence[tuple[tuple[str, str, str], str]], limit: bool
) -> list[tuple[Any, str]]:
    from matplotlib.lines import Line2D

    out = [
        (Line2D([], [], color=GREY, ls=style, marker=marker or None, mfc="none", ms=3.5), text)
        for (_gid, style, marker), text in kinds
    ]
    if limit:
        speed = num(config.max_speed_deg_s, 4)
        out.append(
            (Line2D([], [], color=GREY, ls=":", lw=0.8), f"servo limit 4·A·f = {speed} deg/s")
        )
    return out


def _legend(fig: Any, handles: list[tuple[Any, str]], options: FigureOptions) -> None:
    """One legend below the panels: in a row, or one entry a line in a single column."""
    if handles:
        artists, labels = zip(*handles, strict=True)
        ncols = 1 if options.width_in < STACK_BELOW_IN else len(labels)
        fig.legend(artists, labels, loc="outside lower center", ncols=ncols)


def _empty(axes: Sequence[Any]) -> None:
    for ax in axes:
        ax.text(0.5, 0.5, "no completed trials", ha="center", transform=ax.transAxes)


def _scale(series: Sequence[dict[str, Any]]) -> Any:
    return amplitude_scale(np.concatenate([s["amplitudes_deg"] for s in series] or [[]]))


def fig6_figure(
    trials: Sequence[TrialRecord], config: CampaignConfig, options: FigureOptions
) -> Any:
    """Fig. 6: the tip deflection from the sensors against the camera's (the twin's truth)."""
    series = robot_series(trials, config)
    scale = _scale(series)
    fig, axes = panels(pyplot(), options, 2)
    for s in series:
        _curve(axes[0], s, "tip_sensor_deg", SENSOR, scale)
        _curve(axes[0], s, "tip_camera_deg", CAMERA, scale)
        _curve(axes[0], s, "tip_scaled_deg", SCALED, scale)
        _curve(axes[1], s, "tip_error_pct", ("error", "-", "o"), scale)
    axes[1].axhline(0.0, color=GREY, lw=0.6)
    limit = _servo_limits(axes, series, config.frequency_bounds_hz[1], scale)
    kinds = [
        (SENSOR, "sensor (estimator)"),
        (CAMERA, "camera (on the twin: its truth)"),
        (SCALED, "sensor scaled to the camera's range"),
    ]
    _legend(fig, _handles(config, kinds, limit) if series else [], options)
    for ax, ylabel, letter in zip(axes, (TIP_DEFLECTION.header, ERROR_LABEL), "ab", strict=True):
        ax.set_xlabel(FREQUENCY_LABEL)
        ax.set_ylabel(ylabel)
        panel_letter(ax, letter)
    if series:
        amplitude_colourbar(fig, scale, axes)
    else:
        _empty(axes)
    return fig


def fig7_figure(
    trials: Sequence[TrialRecord], config: CampaignConfig, options: FigureOptions
) -> Any:
    """Fig. 7: the free robot's tip deflection, swimming speed and distance in 15 s."""
    series = robot_series(trials, config)
    scale = _scale(series)
    fig, axes = panels(pyplot(), options, 3)
    keys = (("tip_sensor_deg", "sensor"), ("speed_cm_s", "speed"), ("distance_cm", "distance"))
    for s in series:
        for ax, (key, gid) in zip(axes, keys, strict=True):
            _curve(ax, s, key, (gid, "-", "o"), scale)
    limit = _servo_limits(axes, series, config.frequency_bounds_hz[1], scale)
    _legend(fig, _handles(config, [], limit) if series else [], options)
    labels = (f"{TIP_DEFLECTION.header}, sensor", SPEED_LABEL, DISTANCE_LABEL)
    for ax, ylabel, letter in zip(axes, labels, "abc", strict=True):
        ax.set_xlabel(FREQUENCY_LABEL)
        ax.set_ylabel(ylabel)
        panel_letter(ax, letter)
    if series:
        amplitude_colourbar(fig, scale, axes)
    else:
        _empty(axes)
    return fig


def robot_figure(
    trials: Sequence[TrialRecord], config: CampaignConfig, options: FigureOptions
) -> Any:
    """Fig. 6 or Fig. 7, by the campaign's robot configuration; None for a tank campaign."""
    name = robot_figure_name(config)
    if name is None:
        return None
    return (fig6_figure if name == "fig6" else fig7_figure)(trials, config, options)


def plot_robot(
    trials: Sequence[TrialRecord], config: CampaignConfig, folder: Path, options: FigureOptions
) -> Path | None:
    """``fig6`` or ``fig7`` of a robot campaign into ``folder``; None for a tank campaign."""
    name = robot_figure_name(config)
    fig = robot_figure(trials, config, options)
    if name is None or fig is None:
        return None
    return save(fig, options.path(folder, name), options)
