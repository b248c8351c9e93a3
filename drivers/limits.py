"""Safety limits of the rig: what the driver refuses to send, whatever the caller asks.

A triangular wave of amplitude ``A`` and frequency ``f`` sweeps at ``4*A*f`` rad/s, a sine
peaks at ``2*pi*A*f``, an asymmetric triangle of rise fraction r at ``2*A*f/min(r, 1-r)``
(drivers.waveform.speed_factor); the servo, the clamp and the silicone each bound
amplitude, frequency, speed and the total excursion ``|offset| + A``. The check runs on the
values exactly as they go on the wire (float32), so rounding can never push a request past
a limit.

The speed the guard checks, :func:`peak_speed_rad_s`, is the one the optimiser keeps its
proposals within (:func:`speed_within_limit`, used by ``orchestrator.optimiser.space``):
the proposer and the rig decide on one and the same number, so nothing proposed is refused.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import ArrayLike, NDArray

from drivers.errors import SafetyLimitError
from drivers.waveform import Waveform, speed_factor

_SPEED_NAMES = {"triangle": "4*A*f", "sine": "2*pi*A*f", "asymmetric": "2*A*f/min(r,1-r)"}


def wire_image(value: ArrayLike) -> NDArray[np.float64]:
    """A value as the wire carries it: rounded to float32 (protocol.START_WAVE_STRUCT)."""
    return np.asarray(value, dtype=np.float64).astype(np.float32).astype(np.float64)


def pull_within(value: float, limit: float, scale: float = 1.0) -> float:
    """``value``, or the largest number under it whose image ``value * scale`` passes the
    guard's test against ``limit * scale`` (the image and its float32 wire image at most
    the limit), found in float32 steps of the image. ``scale`` is ``math.pi / 180`` for a
    value in degrees (``math.radians`` multiplies by that very number). A search space
    bound on a limit the wire rounds past (30 deg, 4.8 Hz) is so pulled inside it."""
    x = min(value, limit)
    while max(x * scale, float(wire_image(x * scale))) > limit * scale:
        x = float(np.nextafter(np.float32(x * scale), np.float32(-np.inf))) / scale
    return x


# The firmware holds the rise fraction in steps of 1/65536 (docs/firmware.md): it may play
# one up to half a step nearer 0 or 1 than asked, and a little faster.
RISE_FRACTION_STEP = 1.0 / 65536


def shape_speed_factor(shape: str = "triangle", rise_fraction: float = 0.5) -> float:
    """Peak speed over ``A * f`` of what a device plays for ``shape``: 4 (triangle), 2 pi
    (sine), 2 / min(r, 1 - r) (asymmetric) with r as the wire carries it (float32) and as
    the firmware rounds it (half a RISE_FRACTION_STEP nearer the edge), whichever is
    faster."""
    if shape != "asymmetric":
        return speed_factor(shape)
    r32 = float(wire_image(rise_fraction))
    edge = min(rise_fraction, 1.0 - rise_fraction, r32, 1.0 - r32) - RISE_FRACTION_STEP / 2
    return 2.0 / max(edge, RISE_FRACTION_STEP / 2)


def peak_speed_rad_s(
    frequency_hz: ArrayLike,
    amplitude_rad: ArrayLike,
    shape: str = "triangle",
    rise_fraction: float = 0.5,
) -> NDArray[np.float64]:
    """Peak angular speed of the wave (``4*A*f`` for the triangle; shape_speed_factor), as
    the rig is asked for it and as the wire carries it (float32 frequency and amplitude),
    whichever is faster: the speed the guard checks. Rounding each factor to float32 can add
    ~1e-7 of the speed, enough to lift a setting on the limit over it (4.5 Hz x 33.33 deg at
    600 deg/s: 600.00002 deg/s)."""
    f = np.asarray(frequency_hz, dtype=np.float64)
    a = np.asarray(amplitude_rad, dtype=np.float64)
    k = shape_speed_factor(shape, rise_fraction)
    return np.maximum(k * a * f, k * wire_image(a) * wire_image(f))


def speed_within_limit(
    frequency_hz: ArrayLike,
    amplitude_deg: ArrayLike,
    max_speed_deg_s: float,
    shape: str = "triangle",
    rise_fraction: float = 0.5,
) -> NDArray[np.bool_]:
    """Whether the guard of :meth:`SafetyLimits.from_degrees` (``max_speed_deg_s``) lets
    settings in the user's units (Hz, deg) through on speed; the optimiser's speed test."""
    amplitude_rad = np.radians(np.asarray(amplitude_deg, np.float64))
    speed = peak_speed_rad_s(frequency_hz, amplitude_rad, shape, rise_fraction)
    return np.asarray(speed <= math.radians(max_speed_deg_s))


@dataclass(frozen=True)
class SafetyLimits:
    """Limits in SI units (rad, Hz, rad/s). Defaults suit the paper's tank rig.

    The paper ran up to 30 deg at 5 Hz and 20 deg at 7 Hz (4*A*f up to 600 deg/s); its
    servo could not follow 30 deg above 5 Hz. The defaults leave a little room above that.
    """

    max_amplitude_rad: float = math.radians(35.0)
    max_frequency_hz: float = 8.0
    max_speed_rad_s: float = math.radians(720.0)
    min_offset_rad: float = math.radians(-20.0)
    max_offset_rad: float = math.radians(20.0)
    max_excursion_rad: float = math.radians(50.0)  # |offset| + A: the clamp's end stops
    max_duration_s: float = 3600.0  # one wave; a longer one is a configuration slip

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, int | float) or not math.isfinite(value):
                raise ValueError(f"SafetyLimits.{f.name} must be a finite number, got {value!r}")
            if f.name not in ("min_offset_rad", "max_offset_rad") and value <= 0:
                raise ValueError(f"SafetyLimits.{f.name} must be > 0, got {value!r}")
        if self.min_offset_rad > self.max_offset_rad:
            raise ValueError(
                "SafetyLimits.min_offset_rad must be <= max_offset_rad, got "
                f"{self.min_offset_rad!r} > {self.max_offset_rad!r}"
            )

    @classmethod
    def from_degrees(
        cls,
        max_amplitude_deg: float = 35.0,
        max_frequency_hz: float = 8.0,
        max_speed_deg_s: float = 720.0,
        min_offset_deg: float = -20.0,
        max_offset_deg: float = 20.0,
        max_excursion_deg: float = 50.0,
        max_duration_s: float = 3600.0,
    ) -> SafetyLimits:
        """Build from the degrees a campaign file uses (the user's edge)."""
        return cls(
            max_amplitude_rad=math.radians(max_amplitude_deg),
            max_frequency_hz=max_frequency_hz,
            max_speed_rad_s=math.radians(max_speed_deg_s),
            min_offset_rad=math.radians(min_offset_deg),
            max_offset_rad=math.radians(max_offset_deg),
            max_excursion_rad=math.radians(max_excursion_deg),
            max_duration_s=max_duration_s,
        )

    def check(self, waveform: Waveform) -> None:
        """Raise :class:`SafetyLimitError` naming the first limit the waveform breaks.

        Checked on the float32 values the wire carries and on the float64 request, so
        neither the caller's value nor its rounded image can exceed a limit.
        """
        w = waveform
        speed = float(peak_speed_rad_s(w.frequency_hz, w.amplitude_rad, w.shape, w.rise_fraction))

        for f_hz, a_rad, off_rad in (
            (waveform.frequency_hz, waveform.amplitude_rad, waveform.offset_rad),
            tuple(
                float(np.float32(v))
                for v in (waveform.frequency_hz, waveform.amplitude_rad, waveform.offset_rad)
            ),
        ):
            self._check_values(f_hz, a_rad, off_rad, waveform.cycles, speed, _SPEED_NAMES[w.shape])

    def _check_values(
        self,
        f_hz: float,
        a_rad: float,
        off_rad: float,
        cycles: int,
        speed_rad_s: float,
        speed_name: str = "4*A*f",
    ) -> None:
        deg = math.degrees
        if a_rad > self.max_amplitude_rad:
            raise SafetyLimitError("max_amplitude", deg(a_rad), deg(self.max_amplitude_rad), "deg")
        if f_hz > self.max_frequency_hz:
            raise SafetyLimitError("max_frequency", f_hz, self.max_frequency_hz, "Hz")
        if speed_rad_s > self.max_speed_rad_s:
            raise SafetyLimitError(
                f"max_speed ({speed_name})",
                deg(speed_rad_s),
                deg(self.max_speed_rad_s),
                "deg/s",
            )
        if off_rad > self.max_offset_rad:
            raise SafetyLimitError("max_offset", deg(off_rad), deg(self.max_offset_rad), "deg")
        if off_rad < self.min_offset_rad:
            raise SafetyLimitError("min_offset", deg(off_rad), deg(self.min_offset_rad), "deg")
        if abs(off_rad) + a_rad > self.max_excursion_rad:
            raise SafetyLimitError(
                "max_excursion (|offset|+A)",
                deg(abs(off_rad) + a_rad),
                deg(self.max_excursion_rad),
                "deg",
            )
        duration = cycles / f_hz
        if duration > self.max_duration_s:
            raise SafetyLimitError("max_duration", duration, self.max_duration_s, "s")
