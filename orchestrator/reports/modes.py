"""The paper's Fig. 5d: the first standing and traveling COD modes of a low- and a high-TWI trial.

For the completed trials with the lowest and the highest TWI, the stored estimated shape is
turned into the campaign's TWI field (``twi:`` of the campaign file: the tangent angle, the
displacement or the curvature, in its frame) over the trial's measured cycles, and
decomposed (``estimators.metrics.complex_modes``). The first complex mode splits into a
standing part ``(a - b) u1`` and a traveling part ``b (u1 + i u2)``; each is drawn as
snapshots ``Re(part * e^{-i theta})`` over half a cycle along the body, as the paper's
Fig. 5d draws them: where the traveling part is large, the wave travels there.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from orchestrator.trial_state import TrialStatus

if TYPE_CHECKING:
    from orchestrator.config import CampaignConfig
    from orchestrator.reports.figure_style import FigureOptions
    from orchestrator.store import Store, TrialRecord

log = logging.getLogger(__name__)

UNITS = {"angle": "rad", "displacement": "mm", "curvature": "rad per body length"}
# On the plot angles are in degrees (docs/interfaces.md, "Units"): (unit, factor).
DISPLAY = {
    "angle": ("deg", 180.0 / np.pi),
    "displacement": ("mm", 1.0),
    "curvature": ("deg per body length", 180.0 / np.pi),
}
N_SNAPSHOTS = 8


def trial_modes(store: Store, trial: TrialRecord, config: CampaignConfig) -> Any | None:
    """The first complex mode of the trial's TWI field (None without a stored shape)."""
    from estimators.fields import metric_field
    from estimators.metrics import complex_modes, cycle_window

    blobs = store.blobs(trial.id, "shape.")
    coords = blobs.get("shape.coords")
    if coords is None or coords.shape[0] < 4 or "shape.t_s" not in blobs:
        return None
    meta: dict[str, Any] = {}
    if "shape.meta" in blobs:
        meta = json.loads(blobs["shape.meta"].tobytes().decode())
    t = blobs["shape.t_s"]
    base = blobs.get("shape.base_angle_rad", np.zeros(t.size))
    model = str(meta.get("model", "affine"))
    length = float(meta.get("length_m", config.length_m))
    values = metric_field(coords, length, model, config.twi.field, 50, config.twi.frame, base)  # type: ignore[arg-type]
    if config.twi.field == "displacement":
        values = values * 1000.0  # mm on the plot
    # The trial's own protocol (its recording's wave), else the campaign file's.
    recording = store.load_recording(trial.id)
    wave = getattr(recording, "waveform", None) or config.protocol
    try:
        window = cycle_window(t, trial.frequency_hz, wave.warmup_cycles, wave.measured_cycles)
        return complex_modes(values[window.mask(t)])
    except ValueError:
        return None  # a truncated or motionless trial has no mode to draw


def pick_low_high(trials: Sequence[TrialRecord]) -> list[TrialRecord]:
    """The completed trials with the lowest and the highest TWI (one if they coincide)."""
    scored = [t for t in trials if t.status == TrialStatus.COMPLETED and t.twi is not None]
    if not scored:
        return []
    low = min(scored, key=lambda t: (t.twi, t.index))
    high = max(scored, key=lambda t: (t.twi, -t.index))
    return [low] if low.id == high.id else [low, high]


def plot_modes(
    store: Store,
    trials: Sequence[TrialRecord],
    config: CampaignConfig,
    path: Path,
    options: FigureOptions | None = None,
    warn: Callable[[str], None] = log.warning,
) -> Path | None:
    """Fig. 5d to ``path``; None when no trial has a stored shape to decompose.

    A trial whose stored arrays are damaged is left out, and ``warn`` is told which.
    """
    from orchestrator.reports.figure_style import FigureOptions, save

    opts = options or FigureOptions()
    fig = modes_figure(store, trials, config, opts, warn)
    return None if fig is None else save(fig, path, opts)


def modes_figure(
    store: Store,
    trials: Sequence[TrialRecord],
    config: CampaignConfig,
    opts: FigureOptions,
    warn: Callable[[str], None] = log.warning,
) -> Any:
    """Fig. 5d's figure (None when no trial has a stored shape to decompose)."""
    from orchestrator.store.errors import DamagedRecording

    found = []
    for t in pick_low_high(trials):
        try:
            found.append((t, trial_modes(store, t, config)))
        except DamagedRecording as exc:
            warn(f"{exc}; left out of Fig. 5d")
    picked: list[tuple[TrialRecord, Any]] = [(t, m) for t, m in found if m is not None]
    if not picked:
        return None
    from orchestrator.console.number_format import num
    from orchestrator.reports.figure_style import panel_letter, pyplot, suptitle

    plt = pyplot()
    fig, axes = _part_axes(plt, opts, len(picked))
    stacked = len(axes[0]) == 1
    letters = iter("abcdefgh")
    s = np.linspace(0.0, 1.0, 50)
    theta = np.linspace(0.0, np.pi, N_SNAPSHOTS, endpoint=False)
    cmap = plt.get_cmap("viridis")
    unit, factor = DISPLAY[config.twi.field]
    for row, (trial, modes) in zip(_pairs(axes), picked, strict=True):
        b_u1, b_u2 = modes.traveling
        parts = (
            ("standing", modes.standing[None, :] * np.cos(theta)[:, None]),
            ("traveling", b_u1[None, :] * np.cos(theta)[:, None] + b_u2 * np.sin(theta)[:, None]),
        )
        # Both parts of one trial share the scale of its mode (unit norm, times sqrt energy).
        scale = float(np.sqrt(modes.eigenvalues[0])) * factor
        for ax, (name, snaps) in zip(row, parts, strict=True):
            for k, snap in enumerate(snaps):
                ax.plot(s, scale * snap, color=cmap(k / N_SNAPSHOTS), lw=1.1)
            ax.axhline(0.0, color="grey", lw=0.5)
            setting = (
                f"({num(trial.frequency_hz, 3)} Hz, {num(trial.amplitude_deg, 3)} deg, "
                f"TWI {modes.twi:.2f})"
            )
            # A column's panel has room for the setting on a line of its own only.
            title = f"trial {trial.index}: {name}" + ("\n" if stacked else " ") + setting
            panel_letter(ax, next(letters), title)
            ax.set_xlabel("s (base 0, tip 1)")
            ax.set_ylabel(f"{config.twi.frame}-frame {config.twi.field} ({unit})")
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    snapshots = ScalarMappable(Normalize(0.0, 180.0), cmap)
    bar = fig.colorbar(snapshots, ax=axes, ticks=[0, 45, 90, 135, 180], shrink=0.6)
    bar.set_label("snapshot phase θ (deg)")
    suptitle(fig, "First standing and traveling COD modes, lowest and highest TWI")
    return fig


def _part_axes(plt: Any, opts: FigureOptions, trials: int) -> tuple[Any, Any]:
    """(figure, axes grid): a trial's two parts side by side, or stacked in one column
    below ``STACK_BELOW_IN``; both parts of a trial share their y scale (sizes compare)."""
    from orchestrator.reports.figures import STACK_BELOW_IN

    stacked = opts.width_in < STACK_BELOW_IN
    rows, cols = (2 * trials, 1) if stacked else (trials, 2)
    height = (0.45 if stacked else 0.36) * opts.width_in * trials * (2 if stacked else 1) + 0.5
    fig, axes = plt.subplots(
        rows, cols, figsize=(opts.width_in, height), layout="constrained", squeeze=False
    )
    for first, second in _pairs(axes):
        second.sharey(first)
    return fig, axes


def _pairs(axes: Any) -> list[tuple[Any, Any]]:
    """The (standing, traveling) axes of each trial, whether side by side or stacked."""
    if axes.shape[1] == 2:
        return [(row[0], row[1]) for row in axes]
    column = list(axes[:, 0])
    return list(zip(column[::2], column[1::2], strict=True))
