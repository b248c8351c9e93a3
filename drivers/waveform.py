"""The triangular pitching waveform a trial asks the rig to play.

The wave is defined once here so the firmware, the twin, the safety limits and the
metrics' cycle selection all agree on its phase: ``angle(t) = offset + A * tri(f * t)``
with ``tri`` rising from 0 to +1 at a quarter cycle, back to 0 at half, -1 at three
quarters. Its angular speed is ``4 * A * f`` everywhere.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray


def triangle(phase_cycles: ArrayLike) -> NDArray[np.float64]:
    """Unit triangular wave of the phase in cycles: 0 -> 0, 1/4 -> +1, 1/2 -> 0, 3/4 -> -1."""
    p = np.mod(np.asarray(phase_cycles, dtype=np.float64) + 0.25, 1.0)
    return 1.0 - 4.0 * np.abs(p - 0.5)


@dataclass(frozen=True)
class Waveform:
    """A triangular wave: SI units (Hz, rad); ``cycles`` counts warm-up plus measured cycles."""

    frequency_hz: float
    amplitude_rad: float
    offset_rad: float = 0.0
    warmup_cycles: int = 2
    measured_cycles: int = 10

    def __post_init__(self) -> None:
        for name in ("frequency_hz", "amplitude_rad", "offset_rad"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ValueError(f"Waveform.{name} must be finite, got {value!r}")
        if self.frequency_hz <= 0:
            raise ValueError(f"Waveform.frequency_hz must be > 0, got {self.frequency_hz!r}")
        if self.amplitude_rad < 0:
            raise ValueError(f"Waveform.amplitude_rad must be >= 0, got {self.amplitude_rad!r}")
        if self.warmup_cycles < 0:
            raise ValueError(f"Waveform.warmup_cycles must be >= 0, got {self.warmup_cycles!r}")
        if self.measured_cycles < 1:
            raise ValueError(f"Waveform.measured_cycles must be >= 1, got {self.measured_cycles!r}")

    @property
    def cycles(self) -> int:
        return self.warmup_cycles + self.measured_cycles

    @property
    def period_s(self) -> float:
        return 1.0 / self.frequency_hz

    @property
    def duration_s(self) -> float:
        return self.cycles / self.frequency_hz

    @property
    def peak_speed_rad_s(self) -> float:
        """Angular speed the wave demands (constant for a triangle): 4*A*f."""
        return 4.0 * self.amplitude_rad * self.frequency_hz

    def angle(self, t_s: ArrayLike) -> NDArray[np.float64]:
        """Commanded angle (rad) at device time ``t_s`` from the start of the wave."""
        return self.offset_rad + self.amplitude_rad * triangle(self.frequency_hz * np.asarray(t_s))
