"""A scripted serial port for the host driver's tests: each write the driver makes releases
the next chunk of device bytes, written out frame by frame in the test (the transport is
injected, as PyMeasure's adapters allow), and the device's replies built from
docs/protocol.md's layouts.
"""

from __future__ import annotations

import threading

from drivers import protocol as p


class ScriptedPort:
    """A pyserial-like port: the i-th write releases ``script[i]`` for reading."""

    def __init__(self, script: list[bytes]) -> None:
        self.script = list(script)
        self.written: list[bytes] = []
        self.timeout: float | None = None
        self.is_open = True
        self.port = "scripted"
        self._buf = bytearray()
        self._cv = threading.Condition()

    def write(self, data: bytes) -> int:
        with self._cv:
            self.written.append(bytes(data))
            heartbeat = data[3] == p.Msg.HEARTBEAT  # keep-alives are not part of the script
            if self.script and not heartbeat:
                self._buf += self.script.pop(0)
            self._cv.notify_all()
        return len(data)

    @property
    def in_waiting(self) -> int:
        return len(self._buf)

    def read(self, size: int = 1) -> bytes:
        with self._cv:
            if not self._buf:
                self._cv.wait(self.timeout)
            out = bytes(self._buf[:size])
            del self._buf[:size]
            return out

    def cancel_read(self) -> None:
        with self._cv:
            self._cv.notify_all()

    def open(self) -> None:
        self.is_open = True

    def close(self) -> None:
        self.is_open = False

    def commands(self) -> list[p.Frame]:
        return p.FrameParser().feed(b"".join(self.written))


def ack(cmd: int, cmd_seq: int, dev_seq: int, data: bytes = b"") -> bytes:
    payload = bytes([cmd, cmd_seq & 0xFF, cmd_seq >> 8]) + data
    return p.encode_frame(p.Msg.ACK, dev_seq, payload)


def identity(version: int = 1, bits: int = 12, capabilities: int = 0x0F, servos: int = 1) -> bytes:
    # version, adc bits, max rate 2000 (le), 3 channels, names, firmware id; version 2 adds
    # capabilities and servos
    head = bytes([version, bits]) + (2000).to_bytes(2, "little")
    body = head + b"\x03\x02p1\x02p2\x02p3\x04fw-t"
    return body + bytes([capabilities, servos]) if version == 2 else body


def handshake(bits: int = 12, version: int = 1, capabilities: int = 0x0F) -> list[bytes]:
    return [
        ack(0x01, 0, 0, identity(version, bits, capabilities)),
        ack(0x03, 1, 1),
    ]
