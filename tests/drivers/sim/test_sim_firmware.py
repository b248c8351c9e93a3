"""The simulated firmware at the byte level, on a hand-driven clock.

Each test speaks docs/protocol.md to the device directly and checks what the spec says it
must answer: replies echo the command's seq, refusals carry the documented codes, the
watchdog parks the servo after 1 s of host silence, virtual time stamps samples at exactly
``k / rate`` whatever the wall clock does, and real time releases them with the clock.
"""

from __future__ import annotations

import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers import protocol as p
from drivers.sim.fault_plan import FaultPlan
from drivers.sim.firmware import SimFirmware
from drivers.sim.twin import Twin

WAVE = p.WaveStart(4.0, 0.25, 0.0, 0, 2, 9)  # 0.5 s, float32-exact


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture(scope="module")
def twin() -> Twin:
    return Twin.from_preset("dragonskin", seed=1)


def device(twin: Twin, **kwargs: object) -> tuple[SimFirmware, Clock]:
    clock = Clock()
    return SimFirmware(twin, twin.calibration, clock=clock, **kwargs), clock  # type: ignore[arg-type]


def say(fw: SimFirmware, msg: int, seq: int, payload: bytes = b"") -> list[p.Frame]:
    fw.receive(p.encode_frame(msg, seq, payload))
    return p.FrameParser().feed(fw.output(1 << 20))


def ack_of(frame: p.Frame) -> tuple[int, int, bytes]:
    assert frame.type == p.Msg.ACK, frame
    return p.unpack_ack(frame.payload)


def test_identify_answers_with_version_and_layout(twin: Twin) -> None:
    fw, _ = device(twin)
    (reply,) = say(fw, p.Msg.IDENTIFY, 0x0102)
    cmd, seq, data = ack_of(reply)
    assert (cmd, seq) == (0x01, 0x0102)
    ident = p.unpack_identity(data)
    assert ident.protocol_version == 2
    assert ident.adc_bits == twin.calibration.pressure.adc_bits
    assert ident.channels == ("p1", "p2", "p3")
    # shapes, sync output, e-stop input, stall detection; no position channel; one servo
    assert (ident.capabilities, ident.servos) == (0x0F, 1)


@pytest.mark.parametrize(
    "msg,payload,code",
    [
        (0x42, b"", p.ErrorCode.UNKNOWN_COMMAND),
        (p.Msg.IDENTIFY, b"\x00", p.ErrorCode.BAD_LENGTH),
        (p.Msg.SET_RATE, struct.pack("<H", 0), p.ErrorCode.BAD_ARGUMENT),
        (p.Msg.SET_RATE, struct.pack("<H", 5000), p.ErrorCode.BAD_ARGUMENT),
        # The firmware's own end stops (90 deg), a last line of defence behind the host's.
        (p.Msg.START_WAVE, p.pack_wave_start(p.WaveStart(1.0, 2.0, 0.0, 0, 1, 0)), 3),
        (p.Msg.START_WAVE, p.pack_wave_start(p.WaveStart(float("nan"), 0.1, 0, 0, 1, 0)), 3),
    ],
)
def test_refusals_carry_the_documented_code(
    twin: Twin, msg: int, payload: bytes, code: int
) -> None:
    fw, _ = device(twin)
    (reply,) = say(fw, msg, 7, payload)
    assert reply.type == p.Msg.NAK
    cmd, seq, data = p.unpack_ack(reply.payload)
    assert (cmd, seq) == (msg, 7)
    assert p.unpack_error(data)[0] == code
    assert fw.state == p.DeviceState.PARKED


def test_corrupt_host_frame_is_ignored_and_counted(twin: Twin) -> None:
    fw, _ = device(twin)
    bad = bytearray(p.encode_frame(p.Msg.PARK, 1))
    bad[-1] ^= 1
    fw.receive(bytes(bad))
    assert fw.output(1 << 20) == b""
    (reply,) = say(fw, p.Msg.STATUS, 2)
    assert p.unpack_status(ack_of(reply)[2]).host_frames_rejected == 1


def test_virtual_time_streams_every_sample_on_the_grid_with_a_frozen_clock(twin: Twin) -> None:
    fw, _ = device(twin)
    frames = say(fw, p.Msg.START_WAVE, 3, p.pack_wave_start(WAVE))
    t0, n = struct.unpack("<II", ack_of(frames[0])[2])
    assert n == 500
    frames += p.FrameParser().feed(fw.output(1 << 20))
    data = [f for f in frames if f.type == p.Msg.DATA]
    stamps = [p.DATA_STRUCT.unpack(f.payload)[0] for f in data]
    assert stamps == [(t0 + 1000 * k) & 0xFFFFFFFF for k in range(500)]
    seqs = [f.seq for f in frames]
    assert seqs == list(range(seqs[0], seqs[0] + len(frames)))  # no gaps without faults
    done = p.unpack_wave_done(frames[-1].payload)
    assert (done.tag, done.samples, done.reason) == (9, 500, p.WaveEnd.COMPLETED)
    assert fw.state == p.DeviceState.IDLE


def test_real_time_releases_samples_with_the_clock(twin: Twin) -> None:
    fw, clock = device(twin, realtime=True)
    frames = say(fw, p.Msg.START_WAVE, 3, p.pack_wave_start(WAVE))  # sample 0 is due at once
    clock.t += 0.0105  # then samples at 1, ..., 10 ms
    frames += p.FrameParser().feed(fw.output(1 << 20))
    assert len([f for f in frames if f.type == p.Msg.DATA]) == 11
    clock.t += 0.0001  # not yet the 11 ms sample
    assert fw.output(1 << 20) == b""


def test_duplicate_command_is_answered_again_not_executed_twice(twin: Twin) -> None:
    fw, _ = device(twin)
    first = say(fw, p.Msg.START_WAVE, 5, p.pack_wave_start(WAVE))
    fw.receive(p.encode_frame(p.Msg.START_WAVE, 5, p.pack_wave_start(WAVE)))  # a retry
    again = p.FrameParser().feed(fw.output(1 << 20))
    acks = [f for f in first + again if f.type in (p.Msg.ACK, p.Msg.NAK)]
    assert [f.type for f in acks] == [p.Msg.ACK, p.Msg.ACK]
    assert acks[0] == acks[1]  # the same frame, same device seq
    # A new command (new seq) while the wave plays is refused as BUSY.
    fw2, _ = device(twin, realtime=True)
    say(fw2, p.Msg.START_WAVE, 5, p.pack_wave_start(WAVE))
    (nak,) = [f for f in say(fw2, p.Msg.START_WAVE, 6, p.pack_wave_start(WAVE)) if f.type != 0x82]
    assert nak.type == p.Msg.NAK
    assert p.unpack_error(p.unpack_ack(nak.payload)[2])[0] == p.ErrorCode.BUSY


def test_watchdog_parks_the_servo_when_the_host_falls_silent(twin: Twin) -> None:
    fw, clock = device(twin, realtime=True)
    long_wave = p.WaveStart(1.0, 0.25, 0.0, 0, 5, 1)
    say(fw, p.Msg.START_WAVE, 1, p.pack_wave_start(long_wave))
    for beat in range(2, 6):  # heartbeats every 0.5 s keep it playing
        clock.t += 0.5
        say(fw, p.Msg.HEARTBEAT, beat)
        assert fw.state == p.DeviceState.WAVE
    clock.t += 1.01  # then more than WATCHDOG_S of silence
    frames = p.FrameParser().feed(fw.output(1 << 20))
    kinds = [f.type for f in frames if f.type != p.Msg.DATA]
    assert kinds == [p.Msg.WAVE_DONE, p.Msg.ERROR]
    assert p.unpack_wave_done(frames[-2].payload).reason == p.WaveEnd.WATCHDOG
    assert p.unpack_error(frames[-1].payload)[0] == p.ErrorCode.WATCHDOG
    assert fw.state == p.DeviceState.PARKED
    assert fw.servo_counts == twin.calibration.servo.center_counts


def test_park_mid_wave_ends_it_and_centres_the_servo(twin: Twin) -> None:
    fw, clock = device(twin, realtime=True)
    say(fw, p.Msg.START_WAVE, 1, p.pack_wave_start(WAVE))
    clock.t += 0.1
    frames = say(fw, p.Msg.PARK, 2)
    done = [p.unpack_wave_done(f.payload) for f in frames if f.type == p.Msg.WAVE_DONE]
    assert [d.reason for d in done] == [p.WaveEnd.PARKED]
    assert fw.state == p.DeviceState.PARKED
    assert fw.servo_counts == 2048


def test_faults_are_seeded_and_deterministic(twin: Twin) -> None:
    streams = []
    for _ in range(2):
        fw, _ = device(twin, faults=FaultPlan(seed=5, garbage=0.01, drop=0.05))
        fw.receive(p.encode_frame(p.Msg.START_WAVE, 1, p.pack_wave_start(WAVE)))
        streams.append(fw.output(1 << 20))
    assert streams[0] == streams[1]
    parser = p.FrameParser()
    data = [f for f in parser.feed(streams[0]) if f.type == p.Msg.DATA]
    assert parser.crc_errors > 0 and len(data) < 500


@pytest.mark.parametrize("field,value", [("garbage", 1.5), ("drop", -0.1), ("stall_for_s", -1.0)])
def test_fault_plan_rejects_bad_values(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        FaultPlan(**{field: value})


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(soup=st.binary(max_size=400))
def test_any_host_byte_soup_leaves_the_device_parked_and_talking(twin: Twin, soup: bytes) -> None:
    fw, _ = device(twin)
    fw.receive(soup)  # a device never throws into its host
    p.FrameParser().feed(fw.output(1 << 20))
    assert fw.state in (p.DeviceState.PARKED, p.DeviceState.IDLE)  # random bytes start no wave
    (reply,) = say(fw, p.Msg.IDENTIFY, 0xBEEF)
    assert ack_of(reply)[:2] == (p.Msg.IDENTIFY, 0xBEEF)


def test_tare_in_real_time_answers_after_its_samples(twin: Twin) -> None:
    fw, clock = device(twin, realtime=True)
    assert say(fw, p.Msg.TARE, 4, struct.pack("<IH", 0, 500)) == []  # still averaging
    clock.t += 0.49
    assert fw.output(1 << 20) == b""
    clock.t += 0.02  # 500 samples at 1 kHz have been taken
    (reply,) = p.FrameParser().feed(fw.output(1 << 20))
    cmd, seq, data = ack_of(reply)
    assert (cmd, seq, len(data)) == (p.Msg.TARE, 4, 16)
