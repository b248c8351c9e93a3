"""Protocol version 2's emergency stop and stall detection, on every device: the Python
simulated firmware (``sim://``, the faults from its fault plan) and the compiled firmware
(``simavr://``, the harness closing the e-stop switch on D2, the plant jamming the servo).

The truths are docs/protocol.md's rules, checked on each device's own frames: the e-stop
ends the wave at the first sample it is seen at (flagged), parks the servo, holds the
device in FAULT (refusing a wave with ESTOP) until the switch opens, then clears by itself;
a stall is the 250 ms-th sample in a row (250 at 1 kHz) with the measured angle more than
171 counts (15 deg) from the commanded one, computed here from the DATA frames.
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import numpy as np
import pytest

from drivers import protocol as p
from tests.testing.wire import (
    DEVICES,
    WAIT_S,
    Device,
    Wire,
    close_device,
    data_rows,
    fresh_wire,
    open_device,
    play_frames,
)

ESTOP_AT_S = 0.3
ESTOP_FOR_S = 1.5
STALL_COUNTS = 171  # docs/protocol.md, "Stall"
STALL_SAMPLES = 250  # 250 ms at 1 kHz


@pytest.fixture(params=sorted(DEVICES))
def estop_device(request: pytest.FixtureRequest) -> Iterator[Device]:
    dev = open_device(request.param, f"&estop_after={ESTOP_AT_S}&estop_for={ESTOP_FOR_S}")
    yield dev
    close_device(dev)


@pytest.fixture(params=sorted(DEVICES))
def jam_device(request: pytest.FixtureRequest) -> Iterator[Device]:
    dev = open_device(request.param, "&jam_after=0.3")
    yield dev
    close_device(dev)


def _one(frames: list[p.Frame], msg: int) -> p.Frame:
    (frame,) = [f for f in frames if f.type == msg]
    return frame


def _wait_state(wire: Wire, state: p.DeviceState) -> float:
    """Poll STATUS until ``state``; the wall seconds it took."""
    t = time.monotonic()
    while wire.status().state != state:
        assert time.monotonic() - t < WAIT_S, f"the device never reached {state.name}"
        wire.quiet(0.05)
    return time.monotonic() - t


def test_the_estop_ends_the_wave_parks_and_holds_until_released(estop_device: Device) -> None:
    wire = fresh_wire(estop_device)
    wave = p.WaveStart(1.0, 0.25, 0.0, 0, 3, 51)  # 3 s: the e-stop comes at 0.3 s
    t0, n, frames = play_frames(wire, wave)
    done = p.unpack_wave_done(_one(frames, p.Msg.WAVE_DONE).payload)
    code, _text = p.unpack_error(_one(frames, p.Msg.ERROR).payload)
    assert (done.reason, code) == (p.WaveEnd.ESTOP, p.ErrorCode.ESTOP)
    rows = data_rows(frames)
    assert rows.shape[0] == done.samples < n  # every sample up to the stop, none after
    flags = rows[:, 7]
    assert flags[-1] & p.SampleFlag.ESTOP and not (flags[:-1] & p.SampleFlag.ESTOP).any()
    # The last sample is the first at or after the switch closed (device clock; the
    # co-simulation closes it on its 1 ms tick, the firmware reads it once a sample).
    at_s = ((rows[-1, 0] - t0) & 0xFFFFFFFF) / 1e6
    assert ESTOP_AT_S - 1e-9 <= at_s <= ESTOP_AT_S + 0.003
    status = wire.status()
    assert (status.state, status.servo_counts, status.last_error) == (
        p.DeviceState.FAULT,
        2048,
        p.ErrorCode.ESTOP,
    )
    # Held: a wave, a tare and a rate change are refused with ESTOP; PARK is answered and
    # the device stays in FAULT.
    assert wire.nak_code(p.Msg.START_WAVE, p.pack_wave_start(wave)) == p.ErrorCode.ESTOP
    assert wire.nak_code(p.Msg.TARE, p.TARE_STRUCT.pack(0, 10)) == p.ErrorCode.ESTOP
    assert wire.nak_code(p.Msg.SET_RATE, p.RATE_STRUCT.pack(500)) == p.ErrorCode.ESTOP
    wire.ack(p.Msg.PARK)
    assert wire.status().state == p.DeviceState.FAULT
    # Released: PARKED by itself, and a wave plays again to its end.
    _wait_state(wire, p.DeviceState.PARKED)
    _t0, n2, frames2 = play_frames(wire, p.WaveStart(4.0, 0.1, 0.0, 0, 1, 52))
    done2 = p.unpack_wave_done(_one(frames2, p.Msg.WAVE_DONE).payload)
    assert (done2.samples, done2.reason) == (n2, p.WaveEnd.COMPLETED)


def test_a_jammed_servo_is_a_stall_that_parks(jam_device: Device) -> None:
    wire = fresh_wire(jam_device)
    # 0.5 Hz, 0.6 rad (34 deg): jammed at 0.3 s (20.6 deg), the command swings far past it.
    t0, n, frames = play_frames(wire, p.WaveStart(0.5, 0.6, 0.0, 0, 3, 61))
    done = p.unpack_wave_done(_one(frames, p.Msg.WAVE_DONE).payload)
    code, _text = p.unpack_error(_one(frames, p.Msg.ERROR).payload)
    assert (done.reason, code) == (p.WaveEnd.STALL, p.ErrorCode.STALL)
    rows = data_rows(frames)
    assert rows.shape[0] == done.samples < n
    far = np.abs(rows[:, 2] - rows[:, 1]) > STALL_COUNTS
    # The rule, from the device's own samples: it fired at the 250th far sample in a row.
    assert far[-STALL_SAMPLES:].all() and not far[-STALL_SAMPLES - 1]
    t_s = ((rows[:, 0] - t0) & 0xFFFFFFFF) / 1e6
    assert not far[t_s < 0.3].any()  # the servo followed until it jammed
    status = wire.status()
    assert (status.state, status.servo_counts, status.last_error) == (
        p.DeviceState.PARKED,
        2048,
        p.ErrorCode.STALL,
    )
    if hasattr(jam_device.port, "probe"):  # the pulse on the pin: neutral
        wire.quiet(0.05)
        assert jam_device.port.probe()["pulse_us"] == pytest.approx(1500.0, abs=0.5)
