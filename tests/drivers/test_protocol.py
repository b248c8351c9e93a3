"""The wire protocol at the byte level: CRC, frame layout, the streaming parser.

The independent truths: the CRC-16/CCITT-FALSE catalogue check value and a bit-by-bit
reference implementation written from the polynomial; frame bytes written out by hand
from docs/protocol.md's byte table.
"""

from __future__ import annotations

import struct
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers import protocol as p
from tests.testing.frames import crc_reference


def frame_by_hand(msg_type: int, seq: int, payload: bytes) -> bytes:
    body = bytes([len(payload), msg_type, seq & 0xFF, seq >> 8]) + payload
    crc = crc_reference(body)
    return b"\xa5\x5a" + body + bytes([crc & 0xFF, crc >> 8])


def test_crc_check_value() -> None:
    # The catalogue's check value of CRC-16/CCITT-FALSE (a.k.a. CRC-16/IBM-3740).
    assert p.crc16(b"123456789") == 0x29B1


@given(st.binary(max_size=300))
def test_crc_matches_bitwise_reference(data: bytes) -> None:
    assert p.crc16(data) == crc_reference(data)


def test_worked_example_heartbeat_frame() -> None:
    # docs/protocol.md, worked example 1: HEARTBEAT, seq 0x1234, empty payload.
    frame = p.encode_frame(p.Msg.HEARTBEAT, 0x1234)
    assert frame[:6] == bytes.fromhex("a55a00083412")
    assert frame == frame_by_hand(0x08, 0x1234, b"")
    assert frame.hex() == "a55a0008341243d6"


def _v1_sample_by_hand() -> bytes:
    return (
        (1_000_000).to_bytes(4, "little")
        + (2048).to_bytes(2, "little")
        + (2050).to_bytes(2, "little")
        + b"".join(v.to_bytes(2, "little") for v in (3345, 3346, 3347))
        + (-12345).to_bytes(4, "little", signed=True)
    )


def test_worked_example_data_frame() -> None:
    # docs/protocol.md, worked example 5 (version 2): the v1 fields, then flags 0x01 (the
    # sync output lit) and position INT32_MIN (no position channel), packed by hand.
    payload = _v1_sample_by_hand() + bytes([0x01]) + bytes([0, 0, 0, 0x80])
    assert payload == p.DATA_STRUCT.pack(
        1_000_000, 2048, 2050, 3345, 3346, 3347, -12345, 1, p.POSITION_NOT_AVAILABLE
    )
    frame = p.encode_frame(p.Msg.DATA, 7, payload)
    assert frame == frame_by_hand(0x82, 7, payload)
    assert len(frame) == 31
    assert frame.hex() == "a55a1782070040420f0000080208110d120d130dc7cfffff0100000080adfe"
    row = np.frombuffer(payload, dtype=p.DATA_DTYPE)[0]
    assert (row["flags"], row["position"], row["load"]) == (1, -(2**31), -12345)


def test_version_1_data_frame_and_its_padding() -> None:
    # The version-1 DATA frame (18 bytes), as a v1 board sends it, and the host's padding
    # that reads it as a v2 sample with no flag and no position.
    payload = _v1_sample_by_hand()
    assert payload == p.DATA_V1_STRUCT.pack(1_000_000, 2048, 2050, 3345, 3346, 3347, -12345)
    frame = p.encode_frame(p.Msg.DATA, 7, payload)
    assert frame.hex() == "a55a1282070040420f0000080208110d120d130dc7cfffffa775"
    padded = p.DATA_STRUCT.unpack(payload + p.DATA_V1_PADDING)
    assert padded[-2:] == (0, -(2**31))
    assert (p.data_size(1), p.data_size(2)) == (18, 23)


def test_identify_v2_tail_by_hand() -> None:
    # version 2, 10 bits, 2000 Hz, 3 channels, id "fw", then capabilities 0x0f and 1 servo
    raw = bytes([2, 10, 0xD0, 0x07, 3]) + b"\x02p1\x02p2\x02p3" + b"\x02fw" + bytes([0x0F, 1])
    ident = p.unpack_identity(raw)
    assert (ident.protocol_version, ident.firmware, ident.capabilities, ident.servos) == (
        2,
        "fw",
        0x0F,
        1,
    )
    assert p.pack_identity(ident) == raw
    assert ident.capabilities & p.Capability.STALL_DETECTION
    assert not ident.capabilities & p.Capability.POSITION
    # A version-1 reply ends with the id: no capabilities, one servo.
    v1 = p.unpack_identity(raw[:-2].replace(b"\x02", b"\x01", 1))
    assert (v1.protocol_version, v1.capabilities, v1.servos) == (1, 0, 1)
    with pytest.raises(ValueError, match="capabilities"):
        p.unpack_identity(raw[:-2])  # a version-2 reply cut before its tail


def test_parser_reads_a_clean_stream_in_order() -> None:
    frames = [p.encode_frame(p.Msg.DATA, i, bytes(18)) for i in range(5)]
    parser = p.FrameParser()
    out = parser.feed(b"".join(frames))
    assert [f.seq for f in out] == [0, 1, 2, 3, 4]
    assert all(f.type == p.Msg.DATA and f.payload == bytes(18) for f in out)
    assert (parser.crc_errors, parser.resyncs) == (0, 0)


def test_truncated_frame_completes_on_the_next_read() -> None:
    frame = frame_by_hand(0x80, 3, b"\x01\x02\x00hello")
    parser = p.FrameParser()
    assert parser.feed(frame[:5]) == []
    assert parser.feed(frame[5:11]) == []
    (got,) = parser.feed(frame[11:])
    assert got == p.Frame(0x80, 3, b"\x01\x02\x00hello")


def test_truncated_frame_followed_by_a_good_one() -> None:
    # A frame cut off mid-payload (the device reset): its length byte reaches into the next
    # frame, the CRC fails, and the parser must still find the next frame.
    cut = frame_by_hand(0x82, 1, bytes(range(18)))[:12]
    good = frame_by_hand(0x82, 2, bytes(18))
    parser = p.FrameParser()
    out = parser.feed(cut + good + frame_by_hand(0x82, 3, bytes(18)))
    assert [f.seq for f in out] == [2, 3]
    assert parser.crc_errors == 1


def test_bad_crc_frame_is_dropped_and_counted() -> None:
    bad = bytearray(frame_by_hand(0x82, 1, bytes(18)))
    bad[10] ^= 0x40  # one payload bit
    stream = frame_by_hand(0x82, 0, bytes(18)) + bytes(bad) + frame_by_hand(0x82, 2, bytes(18))
    parser = p.FrameParser()
    assert [f.seq for f in parser.feed(stream)] == [0, 2]
    assert parser.crc_errors == 1


def test_garbage_between_frames_is_skipped() -> None:
    garbage = bytes([0x00, 0x13, 0x5A, 0xFF, 0x42, 0x5A, 0x5A, 0x01])  # no 0xA5 0x5A pair
    stream = frame_by_hand(0x84, 0, b"\x10\x02hi") + garbage + frame_by_hand(0x84, 1, b"\x11\x00")
    parser = p.FrameParser()
    out = parser.feed(stream)
    assert [f.payload for f in out] == [b"\x10\x02hi", b"\x11\x00"]
    assert parser.resyncs == 1
    assert parser.bytes_skipped == len(garbage)


def test_false_sync_with_huge_length_does_not_swallow_good_frames() -> None:
    fake = b"\xa5\x5a\xff\x82"  # a sync pair and a 255-byte length in the noise
    good = b"".join(frame_by_hand(0x82, i, bytes(18)) for i in range(12))
    parser = p.FrameParser()
    out = parser.feed(fake + good)
    assert [f.seq for f in out] == list(range(12))
    assert parser.crc_errors == 1


def test_byte_at_a_time_equals_all_at_once() -> None:
    stream = b"junk" + b"".join(frame_by_hand(0x82, i, bytes([i]) * 18) for i in range(4))
    one = p.FrameParser().feed(stream)
    parser = p.FrameParser()
    many = [f for b in stream for f in parser.feed(bytes([b]))]
    assert one == many
    assert len(one) == 4


@settings(max_examples=300, deadline=None)
@given(st.lists(st.binary(max_size=64), max_size=12))
def test_byte_soup_never_crashes_and_yields_only_checked_frames(chunks: list[bytes]) -> None:
    soup = b"".join(chunks)
    parser = p.FrameParser()
    out = [f for c in chunks for f in parser.feed(c)]
    for f in out:
        encoded = frame_by_hand(f.type, f.seq, f.payload)
        assert encoded in soup  # it was really there, checksum and all


_frames = st.lists(
    st.tuples(st.integers(0, 255), st.integers(0, 0xFFFF), st.binary(max_size=p.MAX_PAYLOAD)),
    max_size=8,
)


@settings(max_examples=200, deadline=None)
@given(_frames, st.data())
def test_encode_decode_round_trip_with_any_chunking(frames: list, data: st.DataObject) -> None:
    stream = b"".join(p.encode_frame(t, s, pl) for t, s, pl in frames)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=6)))
    parser = p.FrameParser()
    out = []
    for a, b in zip([0, *cuts], [*cuts, len(stream)], strict=True):
        out += parser.feed(stream[a:b])
    assert [(f.type, f.seq, f.payload) for f in out] == frames
    assert parser.crc_errors == 0


@settings(max_examples=100, deadline=None)
@given(_frames, st.lists(st.binary(max_size=20).map(lambda b: b.replace(b"\xa5", b"")), min_size=9))
def test_round_trip_survives_interleaved_garbage(frames: list, noise: list[bytes]) -> None:
    stream = b"".join(
        n + p.encode_frame(t, s, pl) for n, (t, s, pl) in zip(noise, frames, strict=False)
    )
    out = p.FrameParser().feed(stream + noise[-1])
    assert [(f.type, f.seq, f.payload) for f in out] == frames


def test_payload_round_trips() -> None:
    ident = p.Identity(1, 12, 2000, ("p1", "p2", "p3"), "fw x")
    assert p.unpack_identity(p.pack_identity(ident)) == ident
    status = p.DeviceStatus(p.DeviceState.WAVE, 16, 123456, 2100, 99, 2, 1000, 1000)
    assert p.unpack_status(p.pack_status(status)) == status
    done = p.WaveDone(7, 5000, 4_000_000_000, int(p.WaveEnd.WATCHDOG))
    assert p.unpack_wave_done(p.pack_wave_done(done)) == done
    start = p.WaveStart(2.0, 0.25, -0.125, 2, 10, 42)  # float32-exact values
    assert p.unpack_wave_start(p.pack_wave_start(start)) == start
    assert p.unpack_error(p.pack_error(19, "overrun")) == (19, "overrun")


def test_start_wave_layout_by_hand() -> None:
    # docs/protocol.md, worked example 3: the v1 fields, then shape 2 (asymmetric triangle),
    # rise fraction 0.25 and a sync every 100 samples.
    wave = p.WaveStart(2.0, 0.25, 0.125, 2, 10, 42, p.Shape.ASYMMETRIC, 0.25, 100)
    v1_part = (
        struct.pack("<f", 2.0)
        + struct.pack("<f", 0.25)
        + struct.pack("<f", 0.125)
        + bytes([2, 0, 10, 0, 42, 0, 0, 0])
    )
    raw = p.pack_wave_start(wave)
    assert raw == v1_part + bytes([2]) + bytes.fromhex("0000803e") + bytes([100, 0])
    assert len(raw) == 27 and p.unpack_wave_start(raw) == wave
    frame = p.encode_frame(p.Msg.START_WAVE, 5, raw)
    assert frame == frame_by_hand(0x04, 5, raw)
    assert frame.hex() == "a55a1b040500000000400000803e0000003e02000a002a000000020000803e640093d9"
    # A version-1 board gets the 20 bytes it knows (shape, rise and sync left out).
    assert p.pack_wave_start(wave, version=1) == v1_part
    assert p.unpack_wave_start(v1_part, version=1) == p.WaveStart(2.0, 0.25, 0.125, 2, 10, 42)


@pytest.mark.parametrize(
    "fn,data",
    [
        (p.unpack_identity, b"\x01\x0c"),
        (p.unpack_identity, b"\x01\x0c\xd0\x07\x01\x05ab"),  # channel name cut short
        (p.unpack_status, b"\x00" * 5),
        (p.unpack_wave_start, b"\x00" * 19),
        (p.unpack_wave_start, b"\x00" * 20),  # a v1 payload is not a v2 one
        (p.unpack_wave_done, b"\x00" * 3),
        (p.unpack_ack, b"\x01"),
        (p.unpack_error, b""),
    ],
)
def test_malformed_payloads_raise_value_error(fn: Callable[[bytes], object], data: bytes) -> None:
    with pytest.raises(ValueError):
        fn(data)


def test_encode_refuses_oversized_payload() -> None:
    with pytest.raises(ValueError, match="payload"):
        p.encode_frame(p.Msg.ERROR, 0, bytes(256))


def test_false_sync_cannot_hold_a_short_command_hostage() -> None:
    # Noise ending in a sync pair and a long length, then one short command: the command
    # must come out now, not after 255 more bytes.
    parser = p.FrameParser()
    out = parser.feed(b"\x00\xa5\x5a\xf0" + frame_by_hand(0x01, 9, b""))
    assert out == [p.Frame(0x01, 9, b"")]
    assert parser.crc_errors == 1
