"""The rig's wire protocol: frames, message payloads, CRC and a streaming parser.

Specified for firmware authors in docs/protocol.md; this module is the host's (and the
simulated firmware's) implementation of it. Pure Python and stdlib only, so both ends of
the link share one definition and the driver stays free of heavy imports.

Frame (all integers little-endian)::

    0xA5 0x5A | len u8 | type u8 | seq u16 | payload (len bytes) | crc u16

``crc`` is CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF; ``binascii.crc_hqx``) over
``len .. payload``, i.e. everything after the sync pair.
"""

from __future__ import annotations

import binascii
import struct
from dataclasses import dataclass
from enum import IntEnum, IntFlag
from typing import NamedTuple

import numpy as np

PROTOCOL_VERSION = 2
SUPPORTED_VERSIONS = (1, 2)  # the host also drives an already-flashed version-1 board
SYNC = b"\xa5\x5a"
HEADER_SIZE = 6  # sync(2) len(1) type(1) seq(2)
CRC_SIZE = 2
MAX_PAYLOAD = 255
OVERHEAD = HEADER_SIZE + CRC_SIZE
CRC_INIT = 0xFFFF
WATCHDOG_S = 1.0  # the device parks the servo after this long without a valid host frame
TARE_SAMPLES_DEFAULT = 500
MAX_TEXT = 200  # ERROR/NAK text bytes; keeps every frame under MAX_PAYLOAD
MEAS_NOT_AVAILABLE = 0xFFFF  # DATA meas_counts when the device measures no servo angle
POSITION_NOT_AVAILABLE = -(2**31)  # DATA position (v2) when the device has no position channel


class Msg(IntEnum):
    """Frame types. Host -> device below 0x80, device -> host from 0x80."""

    IDENTIFY = 0x01
    TARE = 0x02
    SET_RATE = 0x03
    START_WAVE = 0x04
    STOP = 0x05
    PARK = 0x06
    STATUS = 0x07
    HEARTBEAT = 0x08
    ACK = 0x80
    NAK = 0x81
    DATA = 0x82
    WAVE_DONE = 0x83
    ERROR = 0x84


class ErrorCode(IntEnum):
    """Codes of NAK and ERROR frames (docs/protocol.md, "Error codes")."""

    UNKNOWN_COMMAND = 1
    BAD_LENGTH = 2
    BAD_ARGUMENT = 3
    BUSY = 4
    NOT_RUNNING = 5
    WATCHDOG = 16  # host silent longer than WATCHDOG_S: wave aborted, servo parked
    SERVO_FAULT = 17
    SENSOR_FAULT = 18
    OVERRUN = 19  # the device's transmit buffer overflowed: samples were lost
    INTERNAL = 21  # the firmware could not carry the command out (text says why)
    ESTOP = 22  # v2: the emergency-stop input is asserted: wave ended, servo parked, FAULT
    STALL = 23  # v2: the servo did not follow its goal (stalled): wave ended, servo parked


class DeviceState(IntEnum):
    PARKED = 0  # at neutral (0 rad), holding
    IDLE = 1  # holding the last commanded angle
    TARING = 2
    WAVE = 3  # playing a wave and streaming DATA
    FAULT = 4


class WaveEnd(IntEnum):
    """Why a wave ended (WAVE_DONE.reason)."""

    COMPLETED = 0
    STOPPED = 1
    PARKED = 2
    WATCHDOG = 3
    FAULT = 4
    ESTOP = 5  # v2: the emergency-stop input
    STALL = 6  # v2: the servo stalled


class Shape(IntEnum):
    """START_WAVE ``shape`` (v2); the names are drivers.waveform.SHAPES in this order."""

    TRIANGLE = 0
    SINE = 1
    ASYMMETRIC = 2


class Capability(IntFlag):
    """IDENTIFY ``capabilities`` bits (v2)."""

    SHAPES = 0x01  # sine and asymmetric triangle (the triangle is always played)
    SYNC_OUTPUT = 0x02  # the camera sync LED
    ESTOP_INPUT = 0x04  # the emergency-stop input
    STALL_DETECTION = 0x08  # the servo stall check from its potentiometer
    POSITION = 0x10  # the position channel (DATA ``position``)


class SampleFlag(IntFlag):
    """DATA ``flags`` bits (v2)."""

    SYNC = 0x01  # the sync output was lit during this sample
    ESTOP = 0x02  # the emergency-stop input was asserted at this sample


class Frame(NamedTuple):
    type: int
    seq: int
    payload: bytes


def crc16(data: bytes | bytearray | memoryview) -> int:
    """CRC-16/CCITT-FALSE; check value of b"123456789" is 0x29B1."""
    return binascii.crc_hqx(data, CRC_INIT)


def encode_frame(msg_type: int, seq: int, payload: bytes = b"") -> bytes:
    if not 0 <= msg_type <= 0xFF:
        raise ValueError(f"msg_type must fit a byte, got {msg_type!r}")
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload must be at most {MAX_PAYLOAD} bytes, got {len(payload)}")
    body = struct.pack("<BBH", len(payload), msg_type, seq & 0xFFFF) + payload
    return SYNC + body + struct.pack("<H", crc16(body))


class FrameParser:
    """Streaming parser: feed it any bytes, get back only frames whose CRC checks.

    Bytes before a sync pair are skipped (``resyncs`` counts each skip, ``bytes_skipped``
    their total); a frame failing its CRC is counted in ``crc_errors`` and the search
    restarts one byte after its sync, so a corrupted length byte can never swallow good
    frames that follow.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self.crc_errors = 0
        self.resyncs = 0
        self.bytes_skipped = 0
        self.frames = 0

    def reset(self) -> None:
        self._buf.clear()

    def feed(self, data: bytes | bytearray | memoryview) -> list[Frame]:
        buf = self._buf
        buf += data
        out: list[Frame] = []
        pos = 0
        n = len(buf)
        while True:
            start = buf.find(SYNC, pos)
            if start < 0:
                # Keep a trailing first sync byte: its partner may come in the next read.
                keep = n - 1 if n > pos and buf[n - 1] == SYNC[0] else n
                if keep > pos:
                    self.resyncs += 1
                    self.bytes_skipped += keep - pos
                pos = keep
                break
            if start > pos:
                self.resyncs += 1
                self.bytes_skipped += start - pos
                pos = start
            if n - pos < HEADER_SIZE:
                break
            length = buf[pos + 2]
            end = pos + HEADER_SIZE + length + CRC_SIZE
            if end > n:
                # Incomplete. If a whole valid frame starts further on, this start was false
                # (noise that looked like a sync and a long length): reject it now rather
                # than hold a short command hostage until 263 more bytes arrive.
                later = self._next_valid(buf, pos + 1, n)
                if later is None:
                    break
                self.crc_errors += 1
                pos = later
                continue
            crc_rx = buf[end - 2] | (buf[end - 1] << 8)
            if crc16(memoryview(buf)[pos + 2 : end - 2]) != crc_rx:
                self.crc_errors += 1
                pos += 1  # the next sync can start no earlier than here
                continue
            out.append(
                Frame(
                    buf[pos + 3], buf[pos + 4] | (buf[pos + 5] << 8), bytes(buf[pos + 6 : end - 2])
                )
            )
            self.frames += 1
            pos = end
        del buf[:pos]
        return out

    @staticmethod
    def _next_valid(buf: bytearray, start: int, n: int) -> int | None:
        """Index of the first complete, CRC-valid frame at or after ``start``, if any."""
        i = buf.find(SYNC, start)
        view = memoryview(buf)
        while 0 <= i <= n - OVERHEAD:
            end = i + OVERHEAD + buf[i + 2]
            if end <= n and crc16(view[i + 2 : end - 2]) == buf[end - 2] | (buf[end - 1] << 8):
                return i
            i = buf.find(SYNC, i + 1)
        return None


# ---- payloads -------------------------------------------------------------------------

# DATA: version 2 (23 bytes) is version 1's 18 with ``flags u8`` and ``position i32`` added.
DATA_STRUCT = struct.Struct("<IHH3HiBi")  # t_us, cmd, meas, p1..p3, load, flags, position
DATA_V1_STRUCT = struct.Struct("<IHH3Hi")  # version 1: t_us, cmd, meas, p1..p3, load
# The same DATA payload as a numpy record, to read (the host) or write (the simulated
# firmware) a whole wave's samples at once; the one definition of the sample's layout.
DATA_FIELDS: list[tuple[str, str] | tuple[str, str, tuple[int, ...]]] = [
    ("t_us", "<u4"),
    ("cmd", "<u2"),
    ("meas", "<u2"),
    ("p", "<u2", (3,)),
    ("load", "<i4"),
    ("flags", "u1"),
    ("position", "<i4"),
]
DATA_DTYPE = np.dtype(DATA_FIELDS)
# A version-1 sample becomes a version-2 one with these bytes appended (no flags, no position).
DATA_V1_PADDING = struct.pack("<Bi", 0, POSITION_NOT_AVAILABLE)
# A whole DATA frame: the header (sync, len, type, seq), the payload, the CRC.
DATA_FRAME_DTYPE = np.dtype(
    [("sync", "<u2"), ("len", "u1"), ("type", "u1"), ("seq", "<u2"), *DATA_FIELDS, ("crc", "<u2")]
)
assert DATA_DTYPE.itemsize == DATA_STRUCT.size
assert DATA_V1_STRUCT.size + len(DATA_V1_PADDING) == DATA_STRUCT.size
assert DATA_FRAME_DTYPE.itemsize == OVERHEAD + DATA_STRUCT.size
# START_WAVE: f Hz, A rad, offset rad, warmup, measured, tag (v1), then shape, rise
# fraction, sync_every (v2).
START_WAVE_V1_STRUCT = struct.Struct("<fffHHI")
START_WAVE_STRUCT = struct.Struct("<fffHHIBfH")
START_ACK_STRUCT = struct.Struct("<II")  # t0_us of sample 0, number of samples
TARE_STRUCT = struct.Struct("<IH")  # tag, samples
TARE_ACK_STRUCT = struct.Struct("<f3f")  # mean load counts, mean pressure counts
RATE_STRUCT = struct.Struct("<H")
ACK_HEAD = struct.Struct("<BH")  # command type, command seq
STATUS_STRUCT = struct.Struct("<BBIHIIHH")
WAVE_DONE_STRUCT = struct.Struct("<IIIB")  # tag, samples generated, t_end_us, reason
IDENT_HEAD = struct.Struct("<BBHB")  # version, adc bits, max rate Hz, channel count
IDENT_TAIL = struct.Struct("<BB")  # v2, after the firmware id: capabilities, servos
# Each command's payload size (a v2 device; docs/protocol.md section 4).
COMMAND_PAYLOAD_SIZE: dict[int, int] = {
    Msg.IDENTIFY: 0,
    Msg.TARE: TARE_STRUCT.size,
    Msg.SET_RATE: RATE_STRUCT.size,
    Msg.START_WAVE: START_WAVE_STRUCT.size,
    Msg.STOP: 0,
    Msg.PARK: 0,
    Msg.STATUS: 0,
    Msg.HEARTBEAT: 0,
}


def data_size(version: int) -> int:
    """The DATA payload's size a device of protocol ``version`` sends."""
    return DATA_V1_STRUCT.size if version == 1 else DATA_STRUCT.size


@dataclass(frozen=True)
class Identity:
    protocol_version: int
    adc_bits: int
    max_rate_hz: int
    channels: tuple[str, ...]
    firmware: str
    capabilities: int = 0  # Capability bits (v2; 0 for a version-1 device)
    servos: int = 1  # servo outputs driven with the same wave (v2)


@dataclass(frozen=True)
class DeviceStatus:
    state: DeviceState
    last_error: int
    uptime_us: int
    servo_counts: int
    frames_sent: int
    host_frames_rejected: int
    rate_hz: int
    watchdog_ms: int


@dataclass(frozen=True)
class WaveStart:
    frequency_hz: float
    amplitude_rad: float
    offset_rad: float
    warmup_cycles: int
    measured_cycles: int
    tag: int
    shape: int = Shape.TRIANGLE  # v2
    rise_fraction: float = 0.5  # v2: shape 2's rising share of the period
    sync_every: int = 0  # v2: 0 no sync, else the sync output lit at samples 0, N, 2N, ...


@dataclass(frozen=True)
class WaveDone:
    tag: int
    samples: int
    t_end_us: int
    reason: int


def _short_str(text: str) -> bytes:
    raw = text.encode("ascii", "replace")[:MAX_TEXT]
    return bytes([len(raw)]) + raw


def _read_str(payload: bytes, pos: int) -> tuple[str, int]:
    if pos >= len(payload):
        raise ValueError("string length byte missing")
    n = payload[pos]
    raw = payload[pos + 1 : pos + 1 + n]
    if len(raw) != n:
        raise ValueError(f"string of {n} bytes truncated to {len(raw)}")
    return raw.decode("ascii", "replace"), pos + 1 + n


def pack_identity(ident: Identity) -> bytes:
    out = IDENT_HEAD.pack(
        ident.protocol_version, ident.adc_bits, ident.max_rate_hz, len(ident.channels)
    )
    for name in ident.channels:
        out += _short_str(name)
    out += _short_str(ident.firmware)
    if ident.protocol_version >= 2:
        out += IDENT_TAIL.pack(ident.capabilities, ident.servos)
    return out


def unpack_identity(data: bytes) -> Identity:
    if len(data) < IDENT_HEAD.size:
        raise ValueError(f"IDENTIFY reply of {len(data)} bytes is shorter than its header")
    version, bits, rate, n = IDENT_HEAD.unpack_from(data)
    pos = IDENT_HEAD.size
    channels = []
    for _ in range(n):
        name, pos = _read_str(data, pos)
        channels.append(name)
    firmware, pos = _read_str(data, pos)
    if version != 2:  # version 1 ends here; another is refused by its number (VersionMismatch)
        return Identity(version, bits, rate, tuple(channels), firmware)
    if len(data) < pos + IDENT_TAIL.size:
        raise ValueError("IDENTIFY reply of version 2 lacks its capabilities and servos")
    caps, servos = IDENT_TAIL.unpack_from(data, pos)
    return Identity(version, bits, rate, tuple(channels), firmware, caps, servos)


def pack_status(s: DeviceStatus) -> bytes:
    return STATUS_STRUCT.pack(
        int(s.state),
        s.last_error,
        s.uptime_us & 0xFFFFFFFF,
        s.servo_counts,
        s.frames_sent & 0xFFFFFFFF,
        s.host_frames_rejected & 0xFFFFFFFF,
        s.rate_hz,
        s.watchdog_ms,
    )


def unpack_status(data: bytes) -> DeviceStatus:
    if len(data) != STATUS_STRUCT.size:
        raise ValueError(f"STATUS block must be {STATUS_STRUCT.size} bytes, got {len(data)}")
    st, err, up, servo, sent, rej, rate, wd = STATUS_STRUCT.unpack(data)
    if st not in DeviceState._value2member_map_:
        raise ValueError(f"unknown device state {st}")
    return DeviceStatus(DeviceState(st), err, up, servo, sent, rej, rate, wd)


def pack_wave_start(w: WaveStart, version: int = PROTOCOL_VERSION) -> bytes:
    """START_WAVE's payload; ``version`` 1 (20 bytes) carries no shape, rise fraction or sync."""
    head = (w.frequency_hz, w.amplitude_rad, w.offset_rad, w.warmup_cycles, w.measured_cycles)
    if version == 1:
        return START_WAVE_V1_STRUCT.pack(*head, w.tag)
    return START_WAVE_STRUCT.pack(*head, w.tag, w.shape, w.rise_fraction, w.sync_every)


def unpack_wave_start(data: bytes, version: int = PROTOCOL_VERSION) -> WaveStart:
    layout = START_WAVE_V1_STRUCT if version == 1 else START_WAVE_STRUCT
    if len(data) != layout.size:
        raise ValueError(f"START_WAVE must be {layout.size} bytes, got {len(data)}")
    return WaveStart(*layout.unpack(data))


def pack_wave_done(d: WaveDone) -> bytes:
    return WAVE_DONE_STRUCT.pack(d.tag, d.samples, d.t_end_us & 0xFFFFFFFF, d.reason)


def unpack_wave_done(data: bytes) -> WaveDone:
    if len(data) != WAVE_DONE_STRUCT.size:
        raise ValueError(f"WAVE_DONE must be {WAVE_DONE_STRUCT.size} bytes, got {len(data)}")
    return WaveDone(*WAVE_DONE_STRUCT.unpack(data))


def pack_ack(cmd_type: int, cmd_seq: int, data: bytes = b"") -> bytes:
    return ACK_HEAD.pack(cmd_type, cmd_seq & 0xFFFF) + data


def unpack_ack(payload: bytes) -> tuple[int, int, bytes]:
    """(command type, command seq, command-specific data) of an ACK or NAK."""
    if len(payload) < ACK_HEAD.size:
        raise ValueError(f"ACK/NAK of {len(payload)} bytes is shorter than its header")
    cmd_type, cmd_seq = ACK_HEAD.unpack_from(payload)
    return cmd_type, cmd_seq, payload[ACK_HEAD.size :]


def pack_nak(cmd_type: int, cmd_seq: int, code: int, text: str) -> bytes:
    return ACK_HEAD.pack(cmd_type, cmd_seq & 0xFFFF) + bytes([code]) + _short_str(text)


def pack_error(code: int, text: str) -> bytes:
    return bytes([code]) + _short_str(text)


def unpack_error(data: bytes) -> tuple[int, str]:
    """(code, text) of an ERROR payload, or of a NAK's data after its ACK head."""
    if not data:
        raise ValueError("error payload is empty")
    text, _ = _read_str(data, 1)
    return data[0], text


def error_name(code: int) -> str:
    try:
        return ErrorCode(code).name
    except ValueError:
        return f"UNKNOWN_{code}"
