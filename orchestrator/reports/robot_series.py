"""The data behind the robot's figures (the paper's Figs 6 and 7), from a campaign's trials.

- Fig. 6 (the robot on its rod, ``robot.configuration: static``): per amplitude, against the
  frequency in Hz, the sensorised tentacle's tip deflection from the sensors (the campaign's
  estimator, ``tip_deflection_rad``) and from the camera: on the twin, its noise-free truth
  of the same tentacle (``truth_tip_deflection_rad``, stored with every simulated trial);
  the sensor's error against it in percent; and the sensor's curve scaled onto the camera's
  range (the paper's second look at the same data: min to min, max to max).
- Fig. 7 (the robot swimming free, ``configuration: free``): per amplitude, the tip
  deflection from the sensors, the swimming speed (``swim_speed_m_s``, cm/s) and the distance
  the robot travels in 15 s at that speed (``DISTANCE_S``: the paper's Fig. 7 counts 15 s).

Only completed trials that are not excluded are drawn. Amplitudes are grouped as Fig. 5's are
(``write.amplitude_groups``); a group whose frequencies are equally spaced (a sweep,
``write.is_regular``) is drawn as a line, an optimiser's irregular trials as points. Each
group carries the servo speed limit's frequency at its amplitude (``limit_hz``:
``max_speed / (4 A)``, the robot's servos' or the rig's, whichever is lower), where the
paper's 30 deg line stops. Values are in display units (deg, cm/s, cm); a missing value is
NaN. matplotlib is not imported here.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from orchestrator.metric_registry import SWIM_SPEED, TIP_DEFLECTION
from orchestrator.reports.write import amplitude_groups, is_regular
from orchestrator.trial_state import TrialStatus

if TYPE_CHECKING:
    from orchestrator.config import CampaignConfig
    from orchestrator.store import TrialRecord

# The paper's Fig. 7: "traveling 101 cm in 15 seconds".
DISTANCE_S = 15.0
# Which figure a robot campaign gets: its configuration's.
FIGURE_OF = {"static": "fig6", "free": "fig7"}


def robot_figure_name(config: CampaignConfig) -> str | None:
    """``fig6`` for the robot on its rod, ``fig7`` swimming free, None for the tank."""
    return None if config.robot is None else FIGURE_OF[config.robot.configuration]


def scaled_onto(values: NDArray[np.float64], target: NDArray[np.float64]) -> NDArray[np.float64]:
    """``values`` mapped linearly so that their range is ``target``'s (min to min, max to
    max; NaN where either is missing, all NaN when ``values`` has no range)."""
    both = np.isfinite(values) & np.isfinite(target)
    out = np.full_like(values, np.nan)
    if both.sum() < 2:
        return out
    lo, hi = float(values[both].min()), float(values[both].max())
    t_lo, t_hi = float(target[both].min()), float(target[both].max())
    if hi - lo <= 0:
        return out
    out[both] = t_lo + (values[both] - lo) * (t_hi - t_lo) / (hi - lo)
    return out


def _column(trials: Sequence[TrialRecord], column: str, scale: float) -> NDArray[np.float64]:
    return np.array(
        [np.nan if getattr(t, column) is None else getattr(t, column) * scale for t in trials],
        dtype=np.float64,
    )


def drawn_trials(trials: Sequence[TrialRecord]) -> list[TrialRecord]:
    """The trials a robot figure draws: completed and not excluded."""
    return [t for t in trials if t.status == TrialStatus.COMPLETED and t.excluded is None]


def robot_series(trials: Sequence[TrialRecord], config: CampaignConfig) -> list[dict[str, Any]]:
    """Per amplitude group, sorted by frequency: ``frequency_hz``, ``index``,
    ``amplitudes_deg`` (each trial's own), ``amplitude_deg`` (the group's), ``regular``,
    ``limit_hz``, ``tip_sensor_deg``, ``tip_camera_deg``, ``tip_scaled_deg``,
    ``tip_error_pct``, ``speed_cm_s`` and ``distance_cm``."""
    done = drawn_trials(trials)
    if not done:
        return []
    groups = amplitude_groups([t.amplitude_deg for t in done])
    deg, cm_s = TIP_DEFLECTION.display_scale, SWIM_SPEED.display_scale
    out = []
    for g in np.unique(groups):
        members = sorted(
            (t for t, gi in zip(done, groups, strict=True) if gi == g),
            key=lambda t: (t.frequency_hz, t.index),
        )
        f = np.array([t.frequency_hz for t in members], dtype=np.float64)
        sensor = _column(members, "tip_deflection_rad", deg)
        camera = _column(members, "truth_tip_deflection_rad", deg)
        with np.errstate(divide="ignore", invalid="ignore"):
            error = 100.0 * (sensor - camera) / camera
        speed = _column(members, "swim_speed_m_s", cm_s)
        out.append(
            {
                "amplitude_deg": float(g),
                "frequency_hz": f,
                "index": np.array([t.index for t in members]),
                "amplitudes_deg": np.array([t.amplitude_deg for t in members]),
                "regular": is_regular(f),
                "limit_hz": config.max_speed_deg_s / (4.0 * float(g)),
                "tip_sensor_deg": sensor,
                "tip_camera_deg": camera,
                "tip_scaled_deg": scaled_onto(sensor, camera),
                "tip_error_pct": error,
                "speed_cm_s": speed,
                "distance_cm": speed * DISTANCE_S,
            }
        )
    return out
