"""The host driver on protocol version 2 and on a version-1 board, against scripted byte
streams written out frame by frame from docs/protocol.md's layouts.

Truths: the START_WAVE bytes as the layout table spells them (shape, rise fraction, sync
interval after the v1 fields), the DATA flags as sent, the WAVE_DONE reasons and ERROR
codes of the e-stop and the stall and the typed errors docs/protocol.md promises for them;
a version-1 board gets the 20-byte START_WAVE and its 18-byte DATA read as before.
"""

from __future__ import annotations

import struct

import numpy as np
import pytest

from drivers import protocol as p
from drivers.calibration import LoadCellCalibration, RigCalibration
from drivers.errors import (
    DeviceCapabilityError,
    DeviceError,
    EmergencyStopError,
    ServoStallError,
)
from drivers.rig import RigSettings, SerialRig
from drivers.waveform import Waveform
from tests.testing.scripted_port import ScriptedPort, ack, handshake

FAST = RigSettings(command_timeout_s=0.05, command_retries=3, stall_timeout_s=0.2)
TARED = RigCalibration(load=LoadCellCalibration(offset_counts=1.0))
T0 = 5000
WAVE = Waveform(1.0, 0.1, warmup_cycles=0, measured_cycles=1)


def data_v2(seq: int, k: int, flags: int = 0) -> bytes:
    sample = struct.pack("<IHH3Hi", T0 + 1000 * k, 2048, 2048, 1, 1, 1, 0)
    return p.encode_frame(p.Msg.DATA, seq, sample + bytes([flags]) + b"\x00\x00\x00\x80")


def done(seq: int, samples: int, reason: int) -> bytes:
    payload = struct.pack("<IIIB", 0, samples, T0 + 1000 * samples, reason)
    return p.encode_frame(p.Msg.WAVE_DONE, seq, payload)


def error(seq: int, code: int, text: str) -> bytes:
    return p.encode_frame(p.Msg.ERROR, seq, bytes([code, len(text)]) + text.encode())


def parks(seq: int, dev_seq: int) -> list[bytes]:
    return [ack(0x06, seq, dev_seq), ack(0x06, seq + 1, dev_seq + 1)]


def test_a_v2_wave_sends_shape_rise_and_sync_and_reads_the_flags() -> None:
    flags = [1, 0, 0, 1, 0]  # sync every 3 samples: lit at 0 and 3
    stream = b"".join(data_v2(3 + k, k, f) for k, f in enumerate(flags)) + done(8, 5, 0)
    start = ack(0x04, 2, 2, struct.pack("<II", T0, 5))
    port = ScriptedPort([*handshake(version=2), start + stream, *parks(3, 9)])
    wave = Waveform(1.0, 0.1, 0.0, 0, 1, "asymmetric", 0.25)
    with SerialRig(port, TARED, settings=FAST) as rig:
        rec = rig.run(wave, trial_index=0, sync_every=3)
    (cmd,) = [f for f in port.commands() if f.type == p.Msg.START_WAVE]
    # f, A, offset, warmup, measured, tag, then shape 2, r = 0.25, sync_every 3
    assert cmd.payload == (
        struct.pack("<fff", 1.0, 0.1, 0.0)
        + bytes([0, 0, 1, 0, 0, 0, 0, 0])
        + bytes([2])
        + bytes.fromhex("0000803e")
        + bytes([3, 0])
    )
    assert rec.quality.valid, rec.quality.reasons
    assert rec.sample_flags is not None
    np.testing.assert_array_equal(rec.sample_flags, flags)
    assert rec.position_counts is None  # INT32_MIN throughout: no position channel


@pytest.mark.parametrize(
    "reason,code,kind",
    [(p.WaveEnd.ESTOP, 22, EmergencyStopError), (p.WaveEnd.STALL, 23, ServoStallError)],
)
def test_a_wave_cut_by_the_estop_or_a_stall_raises_its_type_with_the_recording(
    reason: int, code: int, kind: type[DeviceError]
) -> None:
    last_flags = p.SampleFlag.ESTOP if reason == p.WaveEnd.ESTOP else 0
    stream = data_v2(3, 0) + data_v2(4, 1, last_flags) + done(5, 2, reason)
    stream += error(6, code, "the text")
    start = ack(0x04, 2, 2, struct.pack("<II", T0, 1000))
    port = ScriptedPort([*handshake(version=2), start + stream, *parks(3, 7)])
    with SerialRig(port, TARED, settings=FAST) as rig, pytest.raises(kind) as info:
        rig.run(WAVE, trial_index=0)
    assert isinstance(info.value, DeviceError) and info.value.code == code
    assert info.value.text == "the text"
    rec = info.value.recording
    assert rec is not None and not rec.quality.valid
    assert rec.quality.frames_received == 2
    assert any(f"wave ended early: {reason.name}" in r for r in rec.quality.reasons)
    assert [f.type for f in port.commands()][-2:] == [p.Msg.PARK, p.Msg.PARK]  # run, close


def test_a_wave_refused_while_the_estop_is_held_is_an_emergency_stop_error() -> None:
    text = b"emergency stop asserted"
    nak = p.encode_frame(p.Msg.NAK, 2, bytes([0x04, 2, 0, 22, len(text)]) + text)
    port = ScriptedPort([*handshake(version=2), nak, *parks(3, 3)])
    with SerialRig(port, TARED, settings=FAST) as rig, pytest.raises(EmergencyStopError) as e:
        rig.run(WAVE, trial_index=0)
    assert (e.value.code, e.value.name) == (22, "ESTOP") and e.value.recording is None


def test_an_estop_error_mid_wave_raises_at_once() -> None:
    stream = data_v2(3, 0) + error(4, 22, "emergency stop: servo parked")
    start = ack(0x04, 2, 2, struct.pack("<II", T0, 1000))
    port = ScriptedPort([*handshake(version=2), start + stream, *parks(3, 5)])
    with SerialRig(port, TARED, settings=FAST) as rig, pytest.raises(EmergencyStopError):
        rig.run(WAVE, trial_index=0)


def test_a_version_1_board_plays_the_triangle_and_nothing_more() -> None:
    samples = b"".join(
        p.encode_frame(
            p.Msg.DATA, 3 + k, struct.pack("<IHH3Hi", T0 + 1000 * k, 2048, 2048, 1, 1, 1, 0)
        )
        for k in range(3)
    )
    start = ack(0x04, 2, 2, struct.pack("<II", T0, 3))
    port = ScriptedPort([*handshake(version=1), start + samples + done(6, 3, 0), *parks(3, 7)])
    with SerialRig(port, TARED, settings=FAST) as rig:
        assert rig.identity is not None and rig.identity.protocol_version == 1
        for shape in ("sine", "asymmetric"):
            with pytest.raises(DeviceCapabilityError, match="triangle only"):
                rig.run(Waveform(1.0, 0.1, 0.0, 0, 1, shape), trial_index=0)
        with pytest.raises(DeviceCapabilityError, match="no sync output"):
            rig.run(WAVE, trial_index=0, sync_every=10)
        assert not [f for f in port.commands() if f.type == p.Msg.START_WAVE]  # none sent
        rec = rig.run(WAVE, trial_index=0)
    (cmd,) = [f for f in port.commands() if f.type == p.Msg.START_WAVE]
    assert cmd.payload == struct.pack("<fffHHI", 1.0, 0.1, 0.0, 0, 1, 0)  # v1's 20 bytes
    assert rec.quality.valid and rec.quality.frames_received == 3
    assert rec.sample_flags is None and rec.position_counts is None


def test_a_v2_device_without_a_capability_is_refused_it() -> None:
    port = ScriptedPort([*handshake(version=2, capabilities=0x00), *parks(2, 2)])
    with SerialRig(port, TARED, settings=FAST) as rig:
        with pytest.raises(DeviceCapabilityError, match="plays the triangle only"):
            rig.run(Waveform(1.0, 0.1, 0.0, 0, 1, "sine"), trial_index=0)
        with pytest.raises(DeviceCapabilityError, match="no sync output"):
            rig.run(WAVE, trial_index=0, sync_every=1)
