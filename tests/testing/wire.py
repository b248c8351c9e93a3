"""The host's side of the rig's link, frame by frame with no driver in between: what the
protocol conformance suites (tests/drivers/sim/test_conformance*.py) speak to each device.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import serial

import drivers.rig  # noqa: F401  (registers the sim:// and simavr:// handlers)
from drivers import protocol as p
from tests.testing.cosim import require_simavr

WAIT_S = 60.0  # wall-clock patience: a starved co-simulation runs slower than real time


@dataclass
class Device:
    kind: str
    port: serial.SerialBase
    adc_bits: int


class Wire:
    """The host's side of the link, frame by frame (no driver in between)."""

    def __init__(self, port: serial.SerialBase) -> None:
        self.port = port
        self.parser = p.FrameParser()
        self.pending: list[p.Frame] = []
        self.seq = 1000
        self.device_seqs: list[int] = []

    def send(self, msg: int, payload: bytes = b"", seq: int | None = None) -> int:
        if seq is None:
            seq = self.seq
            self.seq = (self.seq + 1) & 0xFFFF
        self.port.write(p.encode_frame(msg, seq, payload))
        return seq

    def read_until(self, done: Callable[[p.Frame], bool], timeout: float = WAIT_S) -> list[p.Frame]:
        """Frames up to and including the first for which ``done`` is true."""
        out: list[p.Frame] = []
        deadline = time.monotonic() + timeout
        while True:
            while self.pending:
                f = self.pending.pop(0)
                out.append(f)
                if done(f):
                    return out
            if time.monotonic() > deadline:
                raise AssertionError(f"no awaited frame within {timeout} s; got {out[-5:]}")
            for f in self.parser.feed(self.port.read(self.port.in_waiting or 1)):
                self.device_seqs.append(f.seq)
                self.pending.append(f)

    def quiet(self, seconds: float) -> list[p.Frame]:
        """Whatever arrives within ``seconds`` of wall time."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            for f in self.parser.feed(self.port.read(self.port.in_waiting or 1)):
                self.device_seqs.append(f.seq)
                self.pending.append(f)
        got, self.pending = self.pending, []
        return got

    def command(
        self, msg: int, payload: bytes = b"", seq: int | None = None
    ) -> tuple[p.Frame, list[p.Frame]]:
        """(the reply to this command, every frame before it)."""
        seq = self.send(msg, payload, seq)
        frames = self.read_until(
            lambda f: f.type in (p.Msg.ACK, p.Msg.NAK) and p.unpack_ack(f.payload)[:2] == (msg, seq)
        )
        return frames[-1], frames[:-1]

    def ack(self, msg: int, payload: bytes = b"", seq: int | None = None) -> bytes:
        reply, _ = self.command(msg, payload, seq)
        assert reply.type == p.Msg.ACK, (msg, p.unpack_error(p.unpack_ack(reply.payload)[2]))
        return p.unpack_ack(reply.payload)[2]

    def nak_code(self, msg: int, payload: bytes = b"") -> int:
        reply, _ = self.command(msg, payload)
        assert reply.type == p.Msg.NAK, reply
        return p.unpack_error(p.unpack_ack(reply.payload)[2])[0]

    def status(self) -> p.DeviceStatus:
        return p.unpack_status(self.ack(p.Msg.STATUS))


def start(wire: Wire, wave: p.WaveStart) -> tuple[int, int]:
    """START_WAVE; (t0_us, samples) from its ACK."""
    t0, n = p.START_ACK_STRUCT.unpack(wire.ack(p.Msg.START_WAVE, p.pack_wave_start(wave)))
    return t0, n


def play_frames(wire: Wire, wave: p.WaveStart) -> tuple[int, int, list[p.Frame]]:
    """A whole wave, heartbeats every 0.2 s of wall time, and what follows its WAVE_DONE
    within 0.2 s (an ERROR): (t0, n, every frame after the ACK)."""
    t0, n = start(wire, wave)
    frames: list[p.Frame] = []
    while not any(f.type == p.Msg.WAVE_DONE for f in frames):
        frames += wire.quiet(0.2)
        wire.send(p.Msg.HEARTBEAT)
    return t0, n, frames + wire.quiet(0.2)


def play(wire: Wire, wave: p.WaveStart) -> tuple[int, int, list[p.Frame], p.WaveDone]:
    """A whole wave, heartbeats every 0.2 s of wall time: (t0, n, DATA frames, WAVE_DONE)."""
    t0, n, frames = play_frames(wire, wave)
    data = [f for f in frames if f.type == p.Msg.DATA]
    (done,) = [p.unpack_wave_done(f.payload) for f in frames if f.type == p.Msg.WAVE_DONE]
    return t0, n, data, done


def data_rows(frames: list[p.Frame]) -> np.ndarray:
    """The DATA frames' fields (t_us, cmd, meas, p1..p3, load, flags, position), one row each."""
    rows = [p.DATA_STRUCT.unpack(f.payload) for f in frames if f.type == p.Msg.DATA]
    return np.array(rows, dtype=np.int64).reshape(-1, 9)


def counts_of(rad: np.ndarray) -> np.ndarray:
    return 2048 + np.rint(rad * 4096 / (2 * math.pi))


DEVICES = {
    "sim": "sim://dragonskin?seed=1&realtime=1",
    "simavr": "simavr://dragonskin?seed=1",
}
ADC_BITS = {"sim": 12, "simavr": 10}


def open_device(kind: str, options: str = "") -> Device:
    """The device ``kind`` ("sim" or "simavr"), its URL's options extended by ``options``
    (``&estop_after=0.3``...); the compiled one needs the toolchain (require_simavr)."""
    if kind == "simavr":
        require_simavr()
    port = serial.serial_for_url(DEVICES[kind] + options, baudrate=1_000_000, timeout=0.02)
    return Device(kind, port, ADC_BITS[kind])


def close_device(device: Device) -> None:
    device.port.close()
    if hasattr(device.port, "shutdown"):
        device.port.shutdown()


def fresh_wire(device: Device) -> Wire:
    """A Wire on the (re)opened port, the device parked at 1 kHz and its input drained."""
    if not device.port.is_open:
        device.port.open()  # a SerialRig test closed it; the board kept running
    w = Wire(device.port)
    w.ack(p.Msg.PARK)
    w.ack(p.Msg.SET_RATE, p.RATE_STRUCT.pack(1000))
    w.quiet(0.05)
    return w
