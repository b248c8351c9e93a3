"""The firmware's robot build (``build/tentacle-robot.elf``) on the co-simulated robot:
``simavr://dragonskin?robot=static``.

Independent truths: the host's waveform (drivers.waveform) with the robot's offset for each
of the three servo pins' pulses, measured in CPU cycles by the harness; D9's hardware pulse
for the width of D10's and D11's software ones; a known position put on the draw-wire
sensor's input (the co-simulation's ``place``) for DATA ``position``; docs/protocol.md's
IDENTIFY for the robot (3 servos, capabilities bit 4).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

from drivers import protocol as p
from tests.testing.servo_pulses import CYCLES_PER_US, clock_offset_us, pulse_error_deg
from tests.testing.wire import Device, close_device, data_rows, fresh_wire, open_device, play

SHAPE_ERROR_DEG = 0.05  # D9, as the tank's firmware (docs/firmware.md, "Wave shapes")
# D10 and D11 rise and fall in software, in the compare interrupt or inside the sampling
# interrupt's wait: each edge as late as the interrupt's entry (25 cycles) plus at most one
# other interrupt running (the ADC's, 174 cycles, or the sampling interrupt's tail after its
# wait) and the one instruction the main loop runs between two: 256 cycles, 16 us = 1.44 deg
# bound a width's error (docs/firmware.md, section 10; measured 11.6 us at 1 kHz, 13.3 us
# at 1500 Hz).
EDGE_LATENCY_US = 256 / CYCLES_PER_US
SOFT_ERROR_DEG = SHAPE_ERROR_DEG + EDGE_LATENCY_US * 90 / 1000
SERVO_MIN_US, SERVO_MAX_US = 500, 2500  # firmware/src/config.h: the pulse's clamp
# The position: 2 m of wire over the ADC's 1024 counts (config.h POSITION_FULL_SCALE_MM), a
# difference of two readings each rounded to a count: 1 count = 1.95 mm; simavr converts
# with 1023 counts to the reference, not the chip's 1024 (0.098 % of the distance from the
# sensor's zero, the body starting 0.1 m along it); the millivolts the harness takes, 0.2 mm.
COUNT_MM = 2000 / 1024


def position_tolerance_mm(distance_m: float) -> float:
    return COUNT_MM + (distance_m + 0.1) * 1000 / 1024 + 0.4


@pytest.fixture(scope="module")
def robot() -> Iterator[Device]:
    dev = open_device("simavr", "&robot=static")
    yield dev
    close_device(dev)


def test_identify_says_three_servos_and_the_position_channel(robot: Device) -> None:
    ident = p.unpack_identity(fresh_wire(robot).ack(p.Msg.IDENTIFY))
    assert ident.protocol_version == 2 and ident.servos == 3
    assert ident.capabilities == 0x1F  # the tank's four and bit 4, the position channel
    assert p.Capability.POSITION in p.Capability(ident.capabilities)
    assert "robot" in ident.firmware


def _played_clean(device: Device, wave: p.WaveStart) -> tuple[int, int, dict[str, object]]:
    """The wave played to its end with every D9 pulse inside the clamp (simavr's OC1A can
    make a 2-4 us pulse on an OCR write: tests/drivers/sim/test_firmware_shapes.py), at most
    three tries: (t0, n, the probe, this wave's records only)."""
    for attempt in (1, 2, 3):
        wire = fresh_wire(device)
        c0 = device.port.probe()["cycles"]
        t0, n, _data, done = play(wire, wave)
        probe = device.port.probe()
        trains = [probe["pulses"], *probe["servo_pulses"]]
        trains = [[q for q in train if q[0] >= c0] for train in trains]
        clamped = all(SERVO_MIN_US - 1 <= q[1] <= SERVO_MAX_US + 1 for q in trains[0])
        if done.reason == p.WaveEnd.COMPLETED and clamped:
            triggers = [c for c in probe["triggers"] if c >= c0]
            return t0, n, {"trains": trains, "triggers": triggers}
        assert attempt < 3, f"the wave ended {p.WaveEnd(done.reason).name}, {clamped=}"
    raise AssertionError("unreachable")


def test_the_three_servos_play_the_wave_with_the_robot_offset(robot: Device) -> None:
    a = math.radians(20.0)
    wave = p.WaveStart(2.0, a, a / 2, 0, 2, 91, p.Shape.TRIANGLE, 0.5)  # offset A/2, 1 s
    t0, n, rec = _played_clean(robot, wave)
    trains = rec["trains"]
    assert isinstance(trains, list)
    delta = clock_offset_us(rec["triggers"], t0)  # type: ignore[arg-type]
    bounds = (SHAPE_ERROR_DEG, SOFT_ERROR_DEG, SOFT_ERROR_DEG)
    for pin, train, bound in zip(("D9", "D10", "D11"), trains, bounds, strict=True):
        error_deg, inside = pulse_error_deg(train, delta, t0, n, wave)
        print(f"{pin}: largest pulse error {error_deg:.3f} deg over {inside} pulses")
        assert inside > 300, pin  # a pulse every 3 ms over the wave's 1 s
        assert error_deg <= bound, pin
    # Pulse by pulse, D10 and D11 against D9's hardware pulse of the same frame.
    hard = np.asarray(trains[0], dtype=np.float64)
    for train in trains[1:]:
        soft = np.asarray(train, dtype=np.float64)
        j = np.searchsorted(hard[:, 0], soft[:, 0]) - 1
        ok = j >= 0
        lag_us = (soft[ok, 0] - hard[j[ok], 0]) / CYCLES_PER_US
        assert np.all((lag_us >= 0) & (lag_us <= EDGE_LATENCY_US + 25 / CYCLES_PER_US)), lag_us
        width_us = soft[ok, 1] - hard[j[ok], 1]
        print(f"width against D9: {width_us.min():+.2f} .. {width_us.max():+.2f} us")
        assert np.all(np.abs(width_us) <= EDGE_LATENCY_US), np.abs(width_us).max()


def test_the_position_input_reads_back_a_known_position(robot: Device) -> None:
    """The body put at known distances from where the wave began (on the rod it stays
    there): DATA ``position`` in 0.1 mm counts, each within the ADC's quantisation."""
    placed_m = (0.0, 0.25, 0.6, 1.2)
    wave = p.WaveStart(2.0, math.radians(10.0), math.radians(5.0), 0, 4, 92, p.Shape.TRIANGLE, 0.5)

    def move() -> None:
        for x in placed_m[1:]:
            time.sleep(0.35)
            robot.port.place_robot(x)  # type: ignore[attr-defined]

    robot.port.place_robot(0.0)  # type: ignore[attr-defined]
    mover = threading.Thread(target=move)
    mover.start()
    try:
        _t0, n, data, done = play(fresh_wire(robot), wave)
    finally:
        mover.join()
    assert done.reason == p.WaveEnd.COMPLETED
    position_mm = data_rows(data)[:, 8] / 10.0
    assert position_mm.size == n and position_mm[0] == 0.0  # from where the wave began
    seen = set()
    for value in np.unique(position_mm):
        near = [x for x in placed_m if abs(value - 1000 * x) <= position_tolerance_mm(x)]
        assert near, f"position {value} mm is none of the placed {placed_m} m"
        seen.add(near[0])
    # On a loaded machine the last move may come after the wave's 2 s: the first three, then.
    assert set(placed_m[:3]) <= seen, (seen, np.unique(position_mm))
