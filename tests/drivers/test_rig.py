"""SerialRig against scripted byte streams: handshake, retries, faults, units, safety limits.

The port is scripted (the transport is injected, as PyMeasure's adapters allow): each write
the driver makes releases the next chunk of device bytes, written out frame by frame here.
The independent truths are the byte layouts of docs/protocol.md, the MPXH6115A datasheet
transfer function and the safety limits' own definitions (4*A*f, |offset|+A).
"""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers import protocol as p
from drivers.calibration import LoadCellCalibration, RigCalibration
from drivers.errors import (
    DeviceError,
    ProtocolError,
    SafetyLimitError,
    StallError,
    VersionMismatchError,
)
from drivers.limits import SafetyLimits
from drivers.rig import RigSettings, SerialRig
from drivers.waveform import Waveform
from tests.testing.scripted_port import ScriptedPort, ack, handshake, identity

FAST = RigSettings(command_timeout_s=0.05, command_retries=3, stall_timeout_s=0.2)


def test_handshake_sends_identify_then_set_rate_bytes() -> None:
    port = ScriptedPort(handshake())
    rig = SerialRig(port, settings=FAST)
    assert rig.identity is not None and rig.identity.firmware == "fw-t"
    assert rig.identity.channels == ("p1", "p2", "p3")
    # IDENTIFY seq 0, then SET_RATE seq 1 with 1000 Hz (0x03e8), as in docs/protocol.md.
    assert port.written[0][:6] == bytes.fromhex("a55a00010000")
    assert port.written[1][:8] == bytes.fromhex("a55a02030100e803")
    rig.close()


def test_wrong_protocol_version_is_refused_and_port_closed() -> None:
    port = ScriptedPort([ack(0x01, 0, 0, identity(version=3))])
    with pytest.raises(VersionMismatchError, match="version 3"):
        SerialRig(port, settings=FAST)
    assert not port.is_open


def test_adc_bits_unlike_the_calibration_are_refused() -> None:
    port = ScriptedPort([ack(0x01, 0, 0, identity(bits=10))])
    with pytest.raises(ProtocolError, match=r"10 bits .* states pressure\.adc_bits 12"):
        SerialRig(port, RigCalibration(), settings=FAST)


def test_adc_bits_not_stated_are_taken_from_the_device() -> None:
    port = ScriptedPort([*handshake(bits=10)])
    with SerialRig(port, settings=FAST) as rig:
        assert rig.calibration.pressure.adc_bits == 10
        # 10-bit full scale: 1023 counts are 5 V, i.e. (1 + 0.095) / 0.009 kPa (datasheet).
        assert rig.calibration.pressure.to_kpa(1023) == pytest.approx(1.095 / 0.009)


def test_nak_becomes_device_error_with_code_name() -> None:
    nak = p.encode_frame(p.Msg.NAK, 2, bytes([0x07, 2, 0, 4, 4]) + b"busy")
    port = ScriptedPort([*handshake(), nak])
    with SerialRig(port, settings=FAST) as rig, pytest.raises(DeviceError, match="BUSY"):
        rig.status()


def test_silent_device_is_a_stall_after_retries_with_one_seq() -> None:
    port = ScriptedPort([*handshake(), b"", b"", b"", ack(0x06, 3, 2)])
    with SerialRig(port, settings=FAST) as rig, pytest.raises(StallError, match="STATUS in 3") as e:
        rig.status()
    assert e.value.samples_received == 0  # nothing at all: the campaign counts the rig lost
    status_frames = [f for f in port.commands() if f.type == p.Msg.STATUS]
    assert [f.seq for f in status_frames] == [2, 2, 2]  # retried as one command


def test_lost_reply_is_recovered_by_a_retry() -> None:
    status = p.pack_status(p.DeviceStatus(p.DeviceState.PARKED, 0, 5, 2048, 3, 0, 1000, 1000))
    port = ScriptedPort([*handshake(), b"\xa5\x5a\x09garbled", ack(0x07, 2, 2, status)])
    with SerialRig(port, settings=FAST) as rig:
        got = rig.status()
    assert got.state == p.DeviceState.PARKED and got.servo_counts == 2048


def _wave_script(t0: int, samples: list[tuple[int, ...]], corrupt: set[int]) -> bytes:
    out = b""
    for k, s in enumerate(samples):
        frame = bytearray(p.encode_frame(p.Msg.DATA, 3 + k, p.DATA_V1_STRUCT.pack(*s)))
        if k in corrupt:
            frame[9] ^= 0xFF
        out += bytes(frame) + (b"\x00\x11" if k == 1 else b"")  # and some line noise
    done = p.pack_wave_done(p.WaveDone(5, len(samples), t0 + 5000, 0))
    return out + p.encode_frame(p.Msg.WAVE_DONE, 3 + len(samples), done)


def test_run_converts_counts_and_counts_faults() -> None:
    # Sample clock across the uint32 wrap: t0 = 2**32 - 2500 us, 1 kHz.
    t0 = (1 << 32) - 2500
    samples = [
        ((t0 + 1000 * k) & 0xFFFFFFFF, 2048 + k, 2047 + k, 3345 + k, 2000, 100, -42_760 + k)
        for k in range(5)
    ]
    start_ack = ack(0x04, 2, 2, struct.pack("<II", t0, 5))
    wave = _wave_script(t0, samples, corrupt={2})
    cal = RigCalibration(load=LoadCellCalibration(counts_per_newton=42_760.0, offset_counts=7.0))
    port = ScriptedPort([*handshake(), start_ack + wave, ack(0x06, 3, 9), ack(0x06, 4, 10)])
    limits = SafetyLimits()
    with SerialRig(port, cal, limits, RigSettings(max_dropped_fraction=0.5)) as rig:
        rec = rig.run(Waveform(1.0, 0.1, warmup_cycles=0, measured_cycles=1), trial_index=5)
    q = rec.quality
    assert (q.frames_expected, q.frames_received, q.frames_dropped) == (5, 4, 1)
    assert q.crc_errors == 1 and q.resyncs >= 1
    np.testing.assert_allclose(rec.t_s, [0.0, 0.001, 0.003, 0.004], atol=1e-12)
    # MPXH6115A: P = (counts * 5 / 4095 / 5 + 0.095) / 0.009 kPa.
    kpa = (np.array([3345, 3346, 3348, 3349]) / 4095 + 0.095) / 0.009
    np.testing.assert_allclose(rec.pressure_kpa[:, 0], kpa, rtol=1e-12)
    # Servo: 4096 counts a turn, 2048 at neutral.
    np.testing.assert_allclose(rec.commanded_angle_rad, np.array([0, 1, 3, 4]) * math.tau / 4096)
    np.testing.assert_allclose(rec.thrust_n, (np.array([0, 1, 3, 4]) - 42_767) / 42_760)
    assert q.valid  # 1 of 5 lost is within max_dropped_fraction=0.5, and the cell has a zero
    cmds = [f.type for f in port.commands()]
    assert cmds[-1] == p.Msg.PARK  # parked after the wave


def test_too_many_lost_samples_make_the_trial_invalid() -> None:
    t0 = 1000
    samples = [(t0 + 1000 * k, 2048, 2048, 3000, 3000, 3000, 0) for k in range(5)]
    port = ScriptedPort(
        [
            *handshake(),
            ack(0x04, 2, 2, struct.pack("<II", t0, 5)) + _wave_script(t0, samples, corrupt={1, 3}),
            ack(0x06, 3, 9),
            ack(0x06, 4, 10),
        ]
    )
    cal = RigCalibration(load=LoadCellCalibration(offset_counts=1.0))
    with SerialRig(port, cal, settings=RigSettings(max_dropped_fraction=0.2)) as rig:
        rec = rig.run(Waveform(1.0, 0.1, warmup_cycles=0, measured_cycles=1), trial_index=5)
    assert not rec.quality.valid
    assert rec.quality.frames_dropped == 2
    assert any("max_dropped_fraction" in r for r in rec.quality.reasons)


@pytest.mark.parametrize(
    "kwargs,limit",
    [
        ({"frequency_hz": 1.0, "amplitude_rad": math.radians(36)}, "max_amplitude"),
        ({"frequency_hz": 9.0, "amplitude_rad": 0.01}, "max_frequency"),
        ({"frequency_hz": 7.0, "amplitude_rad": math.radians(30)}, "max_speed"),
        ({"frequency_hz": 1.0, "amplitude_rad": 0.1, "offset_rad": math.radians(25)}, "max_offset"),
        ({"frequency_hz": 1.0, "amplitude_rad": 0.1, "offset_rad": -0.5}, "min_offset"),
        (
            {
                "frequency_hz": 1.0,
                "amplitude_rad": math.radians(32),
                "offset_rad": math.radians(19),
            },
            "max_excursion",
        ),
    ],
)
def test_safety_limit_refuses_before_anything_is_sent(kwargs: dict, limit: str) -> None:
    port = ScriptedPort([*handshake(), ack(0x06, 2, 2)])  # close() parks
    with SerialRig(port, settings=FAST) as rig:
        sent = len(port.written)
        with pytest.raises(SafetyLimitError, match=limit) as info:
            rig.run(Waveform(**kwargs))
        assert info.value.limit.startswith(limit)
        assert len(port.written) == sent


def test_paper_settings_pass_the_default_limits() -> None:
    # The paper ran 20 deg up to 7 Hz and 30 deg up to 5 Hz: 4*A*f = 560 and 600 deg/s.
    limits = SafetyLimits()
    limits.check(Waveform(7.0, math.radians(20)))
    limits.check(Waveform(5.0, math.radians(30), offset_rad=math.radians(15)))


def test_limits_validate_their_fields() -> None:
    with pytest.raises(ValueError, match="max_frequency_hz"):
        SafetyLimits(max_frequency_hz=float("nan"))
    with pytest.raises(ValueError, match="min_offset_rad"):
        SafetyLimits(min_offset_rad=0.5, max_offset_rad=0.1)


class AnsweringPort(ScriptedPort):
    """Answers every command with an ACK; a START_WAVE with zero samples and WAVE_DONE."""

    def __init__(self) -> None:
        super().__init__([])
        self._parser = p.FrameParser()
        self._seq = 0

    def write(self, data: bytes) -> int:
        with self._cv:
            self.written.append(bytes(data))
            for f in self._parser.feed(data):
                extra = b""
                if f.type == p.Msg.IDENTIFY:
                    extra = identity()
                elif f.type == p.Msg.START_WAVE:
                    extra = struct.pack("<II", 0, 0)
                self._buf += ack(f.type, f.seq, self._seq, extra)
                self._seq += 1
                if f.type == p.Msg.START_WAVE:
                    done = p.pack_wave_done(p.WaveDone(0, 0, 0, 0))
                    self._buf += p.encode_frame(p.Msg.WAVE_DONE, self._seq, done)
                    self._seq += 1
            self._cv.notify_all()
        return len(data)


_finite = {"allow_nan": False, "allow_infinity": False}


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    f=st.floats(1e-3, 30.0, **_finite),
    a=st.floats(0.0, 1.5, **_finite),
    off=st.floats(-1.0, 1.0, **_finite),
    max_a=st.floats(0.05, 1.0, **_finite),
    max_f=st.floats(0.5, 20.0, **_finite),
    max_v=st.floats(0.1, 20.0, **_finite),
    off_lim=st.floats(0.0, 0.6, **_finite),
)
def test_no_command_ever_leaves_the_safety_limits(
    f: float, a: float, off: float, max_a: float, max_f: float, max_v: float, off_lim: float
) -> None:
    limits = SafetyLimits(
        max_amplitude_rad=max_a,
        max_frequency_hz=max_f,
        max_speed_rad_s=max_v,
        min_offset_rad=-off_lim,
        max_offset_rad=off_lim,
        max_excursion_rad=max_a + off_lim / 2,
    )
    port = AnsweringPort()
    rig = SerialRig(port, limits=limits, settings=FAST)
    refused = False
    try:
        rig.run(Waveform(f, a, off, warmup_cycles=0, measured_cycles=1))
    except SafetyLimitError:
        refused = True
    finally:
        rig.close()
    starts = [fr for fr in port.commands() if fr.type == p.Msg.START_WAVE]
    assert len(starts) == (0 if refused else 1)

    def within(f_: float, a_: float, off_: float) -> bool:
        return (
            a_ <= max_a
            and f_ <= max_f
            and 4 * a_ * f_ <= max_v
            and -off_lim <= off_ <= off_lim
            and abs(off_) + a_ <= max_a + off_lim / 2
            and 1 / f_ <= limits.max_duration_s
        )

    for frame in starts:
        ws = p.unpack_wave_start(frame.payload, version=1)  # as the v1 device reads them
        assert within(ws.frequency_hz, ws.amplitude_rad, ws.offset_rad)
    if refused:  # and a refusal is never spurious: the request, or its float32 image, was out
        f32 = [float(np.float32(v)) for v in (f, a, off)]
        assert not (within(f, a, off) and within(*f32))


def _status(state: p.DeviceState) -> bytes:
    return p.pack_status(p.DeviceStatus(state, 0, 1, 2048, 1, 0, 1000, 1000))


def test_lost_wave_done_is_resolved_by_asking_the_device() -> None:
    t0 = 5000
    samples = b"".join(
        p.encode_frame(
            p.Msg.DATA, 3 + k, p.DATA_V1_STRUCT.pack(t0 + 1000 * k, 2048, 2048, 1, 1, 1, 0)
        )
        for k in range(3)
    )  # and then WAVE_DONE never comes
    port = ScriptedPort(
        [
            *handshake(),
            ack(0x04, 2, 2, struct.pack("<II", t0, 3)) + samples,
            ack(0x07, 3, 6, _status(p.DeviceState.IDLE)),  # the STATUS probe
            ack(0x06, 4, 7),
            ack(0x06, 5, 8),
        ]
    )
    cal = RigCalibration(load=LoadCellCalibration(offset_counts=1.0))
    settings = RigSettings(stall_timeout_s=0.05, stall_abort_s=0.1, command_timeout_s=0.1)
    with SerialRig(port, cal, settings=settings) as rig:
        rec = rig.run(Waveform(1.0, 0.1, warmup_cycles=0, measured_cycles=1), trial_index=0)
    assert rec.quality.frames_received == 3
    assert not rec.quality.valid
    assert any("WAVE_DONE never arrived" in r for r in rec.quality.reasons)


def test_device_error_mid_wave_raises_and_parks() -> None:
    t0 = 0
    fault = p.encode_frame(p.Msg.ERROR, 4, p.pack_error(17, "servo overload"))
    data = p.encode_frame(p.Msg.DATA, 3, p.DATA_V1_STRUCT.pack(t0, 2048, 2048, 1, 1, 1, 0))
    start = ack(0x04, 2, 2, struct.pack("<II", t0, 1000))
    port = ScriptedPort([*handshake(), start + data + fault, ack(0x06, 3, 5), ack(0x06, 4, 6)])
    with SerialRig(port, settings=FAST) as rig, pytest.raises(DeviceError, match="SERVO") as info:
        rig.run(Waveform(1.0, 0.1, warmup_cycles=0, measured_cycles=1), trial_index=0)
    assert info.value.code == 17 and info.value.text == "servo overload"
    parks = [f.seq for f in port.commands() if f.type == p.Msg.PARK]
    assert parks == [3, 4]  # parked by run() on the error, and again by close()
