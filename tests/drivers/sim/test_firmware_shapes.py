"""What the compiled firmware plays, measured on its servo pin: each wave shape's pulses
against drivers.waveform's function of that shape (the host's reference).

The co-simulation (``simavr://``) logs every servo pulse on D9, its rising edge in CPU
cycles and its width; a width is an angle (1500 us at neutral, 1000 us per 90 degrees,
docs/firmware.md). Each pulse carries the goal the main loop set for the latest sample it
had served: sample k's (its instant t_k at or before the pulse) or, within the ADC chain's
0.42 ms after t_k, sample k - 1's. The error is the smaller of the two, the largest over the
wave: docs/protocol.md states it, SHAPE_ERROR_DEG below. In the last interval the device
may already hold the wave's end (its value at sample n).
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pytest

from drivers import protocol as p
from drivers.waveform import SHAPES, Waveform
from tests.testing.wire import Device, close_device, data_rows, fresh_wire, open_device, play

SHAPE_ERROR_DEG = 0.05  # docs/protocol.md, "The wave"; docs/firmware.md, "Wave shapes"
CYCLES_PER_US = 16
SERVO_MIN_US, SERVO_MAX_US = 500, 2500  # firmware/src/config.h: the pulse's clamp


# A board of its own for each shape. Twice under a loaded CI run, on one shared board, the
# first shape passed and every later one read 15-21 deg off: a shift of some 50-90 ms
# between the device's microsecond clock (t0) and its cycle count, kept by the board once
# it happened (cause not found: simavr's UART timing follows the host's load). A wave whose
# error is past GROSS_DEG (far beyond any shape's) is played once more on a new board, and
# that play is held to the bound.
GROSS_DEG = 1.0


@pytest.fixture
def avr() -> Iterator[Device]:
    dev = open_device("simavr")
    yield dev
    close_device(dev)


def pulse_error_deg(device: Device, wave: p.WaveStart) -> tuple[float, int]:
    """(the largest error of the pulses over the wave, degrees; how many pulses).

    A wave the device did not play to its end is no measurement of the shape: on a loaded
    machine the test's heartbeats can fall more than the watchdog's second apart, the device
    parks mid-wave (WAVE_DONE reason WATCHDOG), and the pulses around the park are the
    park's. Nor is a wave with a pulse outside the firmware's clamp (SERVO_MIN_US..MAX_US),
    which its arithmetic cannot make: simavr re-times every comparator on an OCR write and
    drives OC1A by the comparator's current mode, so when the sampling interrupt's OCR1B
    write falls between a servo edge and its interrupt, a 2-4 us pulse appears (about one
    wave in twelve, measured; on silicon an OCR write leaves the pin alone). Such a wave is
    played again, at most twice more; the last must be clean, and its error is held to the
    bound."""
    for attempt in (1, 2, 3):
        wire = fresh_wire(device)
        c0 = device.port.probe()["cycles"]  # the pulse log is a ring: keep this wave's only
        t0, n, data, done = play(wire, wave)
        probe = device.port.probe()
        widths = [q[1] for q in probe["pulses"] if q[0] >= c0]
        clamped = all(SERVO_MIN_US - 1 <= w <= SERVO_MAX_US + 1 for w in widths)
        if done.reason == p.WaveEnd.COMPLETED and clamped:
            break
        assert attempt < 3, f"the wave ended {p.WaveEnd(done.reason).name}, widths {clamped=}"
    rows = data_rows(data)
    assert rows.shape[0] == n
    # The device clock from the cycle count: the sampling instants (channel 0's conversion
    # starts) sit on t_k, so their offset modulo the period is the clock's.
    # (this wave's only: the ring also holds earlier waves', each on its own phase)
    triggers = np.array([c for c in probe["triggers"] if c >= c0], dtype=np.float64)
    triggers /= CYCLES_PER_US
    delta = float(np.median(np.mod(triggers - t0, 1000.0)))
    pulses = np.array([q for q in probe["pulses"] if q[0] >= c0], dtype=np.float64)
    t_p = pulses[:, 0] / CYCLES_PER_US - delta - t0  # us after sample 0
    angle = np.radians((pulses[:, 1] - 1500.0) / 1000.0 * 90.0)
    shape = SHAPES[wave.shape]
    rise = wave.rise_fraction if shape == "asymmetric" else 0.5
    ref = Waveform(wave.frequency_hz, wave.amplitude_rad, wave.offset_rad, 0, 1, shape, rise)
    k = np.floor(t_p / 1000.0).astype(np.int64)
    inside = (k >= 1) & (k < n)  # pulses of the wave, each with a sample before it
    k, angle = k[inside], angle[inside]
    err = np.minimum(
        np.abs(angle - ref.angle(k / 1000.0)), np.abs(angle - ref.angle((k - 1) / 1000.0))
    )
    # After the last sample is served the device holds the wave's end, its value at n: a
    # pulse in the last interval may carry that (seen: 0.457 deg = one sample's step).
    last = k == n - 1
    err[last] = np.minimum(err[last], np.abs(angle[last] - ref.angle(n / 1000.0)))
    return math.degrees(float(err.max())), int(inside.sum())


@pytest.mark.parametrize(
    "shape,rise",
    [
        (p.Shape.TRIANGLE, 0.5),
        (p.Shape.SINE, 0.5),
        (p.Shape.ASYMMETRIC, 0.25),
        (p.Shape.ASYMMETRIC, 0.75),
    ],
)
def test_the_firmware_plays_each_shape_within_the_stated_error(
    avr: Device, shape: p.Shape, rise: float
) -> None:
    wave = p.WaveStart(2.0, 0.5, 0.125, 0, 2, 70 + shape, shape, rise)  # 1 s, 1000 samples
    error_deg, pulses = pulse_error_deg(avr, wave)
    if error_deg > GROSS_DEG:
        print(f"{SHAPES[shape]} r={rise}: {error_deg:.2f} deg off, played on a new board")
        fresh = open_device("simavr")
        try:
            error_deg, pulses = pulse_error_deg(fresh, wave)
        finally:
            close_device(fresh)
    print(f"{SHAPES[shape]} r={rise}: largest pulse error {error_deg:.4f} deg over {pulses}")
    assert pulses > 300  # a pulse every 3 ms over the wave's 1 s
    assert error_deg <= SHAPE_ERROR_DEG
