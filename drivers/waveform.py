"""The pitching waveform a trial asks the rig to play: a triangle (the paper's), a sine, or an
asymmetric triangle.

The wave is defined once here so the firmware, the twin, the safety limits and the
metrics' cycle selection all agree on its phase: ``angle(t) = offset + A * shape(f * t)``,
every shape at 0 at phase 0, rising, reaching +1 (its peak) and -1 once a cycle. The
triangle ``tri`` rises from 0 to +1 at a quarter cycle, back to 0 at half, -1 at three
quarters; its angular speed is ``4 * A * f`` everywhere. The sine's peak speed is
``2 * pi * A * f``; the asymmetric triangle spends ``rise_fraction`` r of the cycle rising
(from -1 to +1) and the rest falling, at speeds ``2Af/r`` and ``2Af/(1-r)``. These functions
are the reference the devices are tested against (docs/protocol.md, "The wave").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

# The shapes in the order of their wire codes (START_WAVE ``shape``: 0, 1, 2).
SHAPES: tuple[str, ...] = ("triangle", "sine", "asymmetric")


def triangle(phase_cycles: ArrayLike) -> NDArray[np.float64]:
    """Unit triangular wave of the phase in cycles: 0 -> 0, 1/4 -> +1, 1/2 -> 0, 3/4 -> -1."""
    p = np.mod(np.asarray(phase_cycles, dtype=np.float64) + 0.25, 1.0)
    return 1.0 - 4.0 * np.abs(p - 0.5)


def sine(phase_cycles: ArrayLike) -> NDArray[np.float64]:
    """Unit sine of the phase in cycles: 0 -> 0, 1/4 -> +1, 1/2 -> 0, 3/4 -> -1."""
    return np.sin(2.0 * np.pi * np.mod(np.asarray(phase_cycles, dtype=np.float64), 1.0))


def asymmetric_triangle(phase_cycles: ArrayLike, rise_fraction: float) -> NDArray[np.float64]:
    """Unit triangle rising from -1 to +1 over ``rise_fraction`` r of the cycle, falling back
    over the rest; 0 and rising at phase 0 (so its peak is at r/2, its trough at 1 - r/2).
    r = 1/2 is :func:`triangle`."""
    r = float(rise_fraction)
    if not 0.0 < r < 1.0:
        raise ValueError(f"rise_fraction must be in (0, 1), got {rise_fraction!r}")
    p = np.mod(np.asarray(phase_cycles, dtype=np.float64) + r / 2.0, 1.0)
    return np.where(p < r, -1.0 + 2.0 * p / r, 1.0 - 2.0 * (p - r) / (1.0 - r))


def unit_wave(
    shape: str, phase_cycles: ArrayLike, rise_fraction: float = 0.5
) -> NDArray[np.float64]:
    """The unit wave of ``shape`` (one of :data:`SHAPES`) at the phase in cycles."""
    if shape == "triangle":
        return triangle(phase_cycles)
    if shape == "sine":
        return sine(phase_cycles)
    if shape == "asymmetric":
        return asymmetric_triangle(phase_cycles, rise_fraction)
    raise ValueError(f"unknown wave shape {shape!r} (known: {', '.join(SHAPES)})")


def speed_factor(shape: str, rise_fraction: float = 0.5) -> float:
    """Peak angular speed of the unit wave at 1 Hz: the wave's peak speed is this x A x f
    (triangle 4, sine 2 pi, asymmetric 2 / min(r, 1 - r))."""
    if shape == "triangle":
        return 4.0
    if shape == "sine":
        return 2.0 * math.pi
    if shape == "asymmetric":
        return 2.0 / min(rise_fraction, 1.0 - rise_fraction)
    raise ValueError(f"unknown wave shape {shape!r} (known: {', '.join(SHAPES)})")


@dataclass(frozen=True)
class Waveform:
    """A pitching wave: SI units (Hz, rad); ``cycles`` counts warm-up plus measured cycles.

    ``shape`` is one of :data:`SHAPES` (default the paper's triangle); ``rise_fraction`` is
    the asymmetric triangle's rising share of the period (ignored by the other shapes).
    """

    frequency_hz: float
    amplitude_rad: float
    offset_rad: float = 0.0
    warmup_cycles: int = 2
    measured_cycles: int = 10
    shape: str = "triangle"
    rise_fraction: float = 0.5

    def __post_init__(self) -> None:
        for name in ("frequency_hz", "amplitude_rad", "offset_rad", "rise_fraction"):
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
        if self.shape not in SHAPES:
            raise ValueError(
                f"Waveform.shape must be one of {', '.join(SHAPES)}, got {self.shape!r}"
            )
        if not 0.0 < self.rise_fraction < 1.0:
            raise ValueError(
                f"Waveform.rise_fraction must be in (0, 1), got {self.rise_fraction!r}"
            )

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
        """Peak angular speed the wave demands: 4*A*f for the triangle (constant), 2*pi*A*f
        for the sine, 2*A*f/min(r, 1-r) for the asymmetric triangle."""
        factor = speed_factor(self.shape, self.rise_fraction)
        return factor * self.amplitude_rad * self.frequency_hz

    def angle(self, t_s: ArrayLike) -> NDArray[np.float64]:
        """Commanded angle (rad) at device time ``t_s`` from the start of the wave."""
        phase = self.frequency_hz * np.asarray(t_s)
        return self.offset_rad + self.amplitude_rad * unit_wave(
            self.shape, phase, self.rise_fraction
        )
