"""The speed guard for every wave shape: no wave the guard admits is played faster than the
limit, measured on the command the simulated device itself samples.

Independent truths: the device's sampled command (drivers.sim.wave_events decodes the
START_WAVE payload as the device reads it, drivers.waveform's function gives the angle at
each sample instant) differenced sample by sample, at a rate dense enough that the
differences reach the wave's true peak speed, and the closed forms 4Af, 2 pi A f and
2Af / min(r, 1 - r).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers import protocol as p
from drivers.errors import SafetyLimitError
from drivers.limits import SafetyLimits, peak_speed_rad_s
from drivers.rig_wave import wave_start
from drivers.sim.wave_events import wave_of
from drivers.waveform import SHAPES, Waveform

LIMITS = SafetyLimits.from_degrees(max_speed_deg_s=600.0)
V2_DEVICE = p.Identity(2, 12, 2000, ("p1", "p2", "p3"), "test", 0x0F, 1)
RATE_HZ = 20_000  # dense: a sample step is at most 1/2500 of a cycle at 8 Hz


def played_speed_rad_s(wave: Waveform) -> float:
    """The largest speed between two samples of the command the device plays for ``wave``
    (one whole cycle), from the START_WAVE payload as the device decodes it."""
    start, version = wave_start(wave, 0, 0, V2_DEVICE)
    device_wave = wave_of(p.unpack_wave_start(p.pack_wave_start(start, version)))
    assert isinstance(device_wave, Waveform)
    t = np.arange(round(RATE_HZ / device_wave.frequency_hz) + 1) / RATE_HZ
    return float(np.max(np.abs(np.diff(device_wave.angle(t)))) * RATE_HZ)


@settings(max_examples=300, deadline=None)
@given(
    f=st.floats(0.2, 8.0),
    a_deg=st.floats(0.5, 35.0),
    shape=st.sampled_from(SHAPES),
    rise=st.floats(0.05, 0.95),
)
def test_no_admitted_wave_is_played_faster_than_the_limit(
    f: float, a_deg: float, shape: str, rise: float
) -> None:
    wave = Waveform(f, math.radians(a_deg), 0.0, 0, 1, shape, rise)
    try:
        LIMITS.check(wave)
    except SafetyLimitError:
        return
    # 1e-9: the float64 rounding of a difference of two angles, not of the wave
    assert played_speed_rad_s(wave) <= LIMITS.max_speed_rad_s * (1 + 1e-9)


@pytest.mark.parametrize(
    "shape,rise,factor",
    [
        ("triangle", 0.5, 4.0),
        ("sine", 0.5, 2 * math.pi),
        ("asymmetric", 0.25, 8.0),
        ("asymmetric", 0.8, 10.0),
    ],
)
def test_the_guards_speed_is_the_played_peak(shape: str, rise: float, factor: float) -> None:
    # float32-exact settings: the guard's speed is the closed form, and the device reaches it.
    wave = Waveform(2.0, 0.25, 0.0, 0, 1, shape, rise)
    guard = float(peak_speed_rad_s(2.0, 0.25, shape, rise))
    assert guard == pytest.approx(factor * 0.25 * 2.0, rel=1e-4)  # 1e-4: the 1/65536 margin
    assert played_speed_rad_s(wave) == pytest.approx(guard, rel=1e-3)
    assert played_speed_rad_s(wave) <= guard * (1 + 1e-9)


def test_a_sine_is_refused_where_its_triangle_passes() -> None:
    # 4.5 Hz x 30 deg: 540 deg/s as a triangle, 848 deg/s as a sine (limit 600)
    LIMITS.check(Waveform(4.5, math.radians(30.0), 0.0, 0, 1))
    with pytest.raises(SafetyLimitError, match=r"max_speed \(2\*pi\*A\*f\)"):
        LIMITS.check(Waveform(4.5, math.radians(30.0), 0.0, 0, 1, "sine"))
