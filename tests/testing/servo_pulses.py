"""A servo pin's pulses against the host's waveform: the co-simulated firmware's shape error.

The harness (firmware/sim/harness.c) logs each pulse on a servo pin as its rising edge in CPU
cycles and its width in microseconds; a width is an angle (1500 us at neutral, 1000 us per
90 degrees, docs/firmware.md). Each pulse carries the goal the main loop set for the latest
sample it had served: sample k's (its instant t_k at or before the pulse) or, within the ADC
chain's conversion time after t_k, sample k - 1's; in the last interval the device may
already hold the wave's end (its value at sample n). :func:`pulse_error_deg` is the largest
of the smaller of those errors over a wave, as tests/drivers/sim/test_firmware_shapes.py
measures D9's.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from drivers import protocol as p
from drivers.waveform import SHAPES, Waveform

CYCLES_PER_US = 16
SAMPLE_US = 1000.0  # the tests' rate: 1 kHz


def clock_offset_us(triggers: Sequence[int], t0_us: int) -> float:
    """The device clock against the cycle count: the sampling instants (channel 0's
    conversion starts, in cycles) sit on the samples' instants, so their offset modulo the
    period is the clock's."""
    t = np.asarray(triggers, dtype=np.float64) / CYCLES_PER_US
    return float(np.median(np.mod(t - t0_us, SAMPLE_US)))


def pulse_error_deg(
    pulses: Sequence[tuple[int, float]], delta_us: float, t0_us: int, n: int, wave: p.WaveStart
) -> tuple[float, int]:
    """(the largest error of ``pulses`` over the wave of ``n`` samples from ``t0_us``, in
    degrees; how many pulses fell inside it). ``delta_us``: :func:`clock_offset_us`."""
    arr = np.asarray(pulses, dtype=np.float64).reshape(-1, 2)
    t_p = arr[:, 0] / CYCLES_PER_US - delta_us - t0_us  # us after sample 0
    angle = np.radians((arr[:, 1] - 1500.0) / 1000.0 * 90.0)
    shape = SHAPES[wave.shape]
    rise = wave.rise_fraction if shape == "asymmetric" else 0.5
    ref = Waveform(wave.frequency_hz, wave.amplitude_rad, wave.offset_rad, 0, 1, shape, rise)
    k = np.floor(t_p / SAMPLE_US).astype(np.int64)
    inside = (k >= 1) & (k < n)  # pulses of the wave, each with a sample before it
    k, angle = k[inside], angle[inside]
    sample_s = SAMPLE_US / 1e6
    err = np.minimum(
        np.abs(angle - ref.angle(k * sample_s)), np.abs(angle - ref.angle((k - 1) * sample_s))
    )
    last = k == n - 1
    err[last] = np.minimum(err[last], np.abs(angle[last] - ref.angle(n * sample_s)))
    return (math.degrees(float(err.max())) if err.size else math.inf), int(inside.sum())
