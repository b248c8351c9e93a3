"""The swimming speed of a free robot: the slope of its position against time, steady strokes.

Which part of a trial is steady: the body starts at rest and its speed approaches the
steady one as ``U tanh(t / tau)``, with ``tau = m / (1/2 rho CdA U)`` for a body of mass
(and added mass) ``m`` against a quadratic resistance (docs/twin-calibration.md, "The
swimming robot": about 0.7 s at the twin's slowest, 1.8 cm/s at 1 Hz, 0.2 s at 7 cm/s). So
the speed is taken over the trial's measured cycles that begin at least ``accelerate_s``
after the wave started (2 s by default, three time constants at the slowest: the speed is
then within 1 % of the steady one), whole cycles only, so the stroke's surge within a
cycle averages out. The slope is a least-squares line through the position samples of
those cycles (the encoder's counts are quantised; a line through all of them reads less
noise than the two ends).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from estimators.metrics import cycle_window
from estimators.types import Scores

MIN_STEADY_CYCLES = 2  # a slope over fewer whole strokes reads the surge, not the speed


@dataclass(frozen=True)
class SwimScores(Scores):
    """A robot trial's scores: the sensorised tentacle's, and the body's swimming speed.

    ``swim_start_s`` and ``swim_cycles`` say over which steady part the speed was taken.
    """

    swim_speed_m_s: float | None = None
    swim_start_s: float | None = None
    swim_cycles: int | None = None


def steady_start_cycle(frequency_hz: float, warmup_cycles: int, accelerate_s: float) -> int:
    """The first cycle of the steady part: after the warm-up and at least ``accelerate_s``."""
    return max(int(warmup_cycles), math.ceil(accelerate_s * frequency_hz - 1e-9))


def swim_speed(
    t_s: ArrayLike,
    position_m: ArrayLike,
    frequency_hz: float,
    warmup_cycles: int,
    measured_cycles: int,
    accelerate_s: float,
) -> tuple[float, float, int]:
    """(speed m/s, start of the steady part s, its whole cycles) of one trial.

    Raises:
        ValueError: fewer than ``MIN_STEADY_CYCLES`` whole cycles of the measured ones
            begin ``accelerate_s`` after the wave's start, or the arrays disagree.
    """
    t = np.asarray(t_s, dtype=np.float64)
    x = np.asarray(position_m, dtype=np.float64)
    if t.shape != x.shape or t.ndim != 1:
        raise ValueError(f"position has shape {x.shape}, the time {t.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("the position channel holds non-finite values")
    first = steady_start_cycle(frequency_hz, warmup_cycles, accelerate_s)
    n = warmup_cycles + measured_cycles - first
    if n < MIN_STEADY_CYCLES:
        raise ValueError(
            f"at {frequency_hz:g} Hz only {max(n, 0)} of the measured cycles begin "
            f"{accelerate_s:g} s after the start (robot.accelerate_s); the swimming speed "
            f"needs {MIN_STEADY_CYCLES}: add protocol.measured_cycles"
        )
    window = cycle_window(t, frequency_hz, first, n)
    keep = window.mask(t)
    slope = np.polyfit(t[keep] - window.start_s, x[keep], 1)[0]
    return float(slope), window.start_s, window.n_cycles
