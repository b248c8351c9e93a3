"""The compiled firmware under a flood: host bytes back to back at the full 1 000 000 baud.

The co-simulation runs in this process, unpaced (drivers.sim.simavr_process.CoSimulation,
one millisecond of device time per tick), so everything is measured on the simulated clock
and the machine's load cannot change a result. The host keeps the harness's input queue
full, so the simulated UART receives a byte every 10 us for as long as the flood lasts.

Independent truths: the device's own frame sequence numbers and uptime (a reboot restarts
both), the harness's count of starts at the reset vector, the sampling grid
``t0 + k / rate``, and the count of frames the host wrote.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import serial

from drivers import protocol as p
from drivers.sim.cosim import DEFAULT_ELF, F_CPU
from drivers.sim.simavr_process import BOOT_TICKS, CoSimulation
from tests.testing.cosim import require_simavr

BAUD = 1_000_000
AHEAD_BYTES = 400  # host bytes queued beyond what the UART has taken: it never runs dry
FLOOD_MS = 2200  # of device time: the bursts lasted 2 s
FIRST_SEQ = 10_000


class FloodHost:
    """Drives the co-simulation tick by tick and keeps the wire's device frames."""

    def __init__(self) -> None:
        require_simavr()
        self.sim = CoSimulation("dragonskin", 1, str(DEFAULT_ELF))
        for _ in range(BOOT_TICKS):
            self.sim.tick()
        self.port = serial.Serial(self.sim.harness.pty, BAUD, timeout=0)
        self.parser = p.FrameParser()
        self.frames: list[p.Frame] = []
        self.written = 0
        self.after_reply = 0

    def write(self, data: bytes) -> None:
        self.port.write(data)
        self.written += len(data)

    def tick(self) -> None:
        self.sim.tick()
        self.frames += self.parser.feed(self.port.read(1 << 16))

    def delivered(self) -> int:
        """Host bytes the simulated UART has received so far."""
        return int(self.sim.harness.stats().uart_in)

    def command(self, msg: int, payload: bytes, seq: int) -> bytes:
        """Send one command and tick until its ACK; its data."""
        mark = len(self.frames)
        self.write(p.encode_frame(msg, seq, payload))
        for _ in range(2000):
            self.tick()
            for i, f in enumerate(self.frames[mark:], mark):
                if f.type in (p.Msg.ACK, p.Msg.NAK) and p.unpack_ack(f.payload)[:2] == (msg, seq):
                    assert f.type == p.Msg.ACK, p.unpack_error(p.unpack_ack(f.payload)[2])
                    self.after_reply = i + 1  # the frames after it (a wave's first sample)
                    return p.unpack_ack(f.payload)[2]
        raise AssertionError(f"no reply to {msg:#x} seq {seq} within 2 s of device time")

    def flood(self, make_frame: object, ms: int) -> int:
        """``ms`` ticks with the UART's input never idle; frames written."""
        assert callable(make_frame)
        sent = 0
        for _ in range(ms):
            while self.written - self.delivered() < AHEAD_BYTES:
                self.write(make_frame(sent))
                sent += 1
            self.tick()
        return sent

    def drain(self, ms: int) -> None:
        """Let the queued input reach the device and the replies come back."""
        for _ in range(ms):
            self.tick()
        assert self.delivered() == self.written  # every byte the host wrote reached the UART

    def close(self) -> None:
        self.port.close()


def status_frame(i: int) -> bytes:
    return p.encode_frame(p.Msg.STATUS, FIRST_SEQ + i, b"")  # distinct seqs: none a retry


def test_commands_written_back_to_back_are_all_answered() -> None:
    # The flood's load shedding is for a host far ahead of its replies, not for a burst.
    host = FloodHost()
    try:
        burst = [
            (p.Msg.SET_RATE, 1, p.RATE_STRUCT.pack(500)),
            (p.Msg.START_WAVE, 2, p.pack_wave_start(p.WaveStart(2.0, 0.1, 0.0, 0, 1, 5))),
            (p.Msg.IDENTIFY, 3, b""),
            (p.Msg.STATUS, 4, b""),
        ]
        host.write(b"".join(p.encode_frame(m, s, pl) for m, s, pl in burst))
        host.drain(100)
    finally:
        host.close()
    replies = [p.unpack_ack(f.payload)[:2] for f in host.frames if f.type == p.Msg.ACK]
    assert replies == [(m, s) for m, s, _pl in burst]


@pytest.mark.parametrize("rate", [1000, 1500])  # 1500 Hz: the firmware's max_rate_hz
def test_a_flood_of_status_frames_keeps_the_device_up_sampling_and_accounting(rate: int) -> None:
    host = FloodHost()
    try:
        host.command(p.Msg.SET_RATE, p.RATE_STRUCT.pack(rate), 1)
        before = p.unpack_status(host.command(p.Msg.STATUS, b"", 2))
        wave = p.pack_wave_start(p.WaveStart(1.0, 0.2, 0.0, 0, 3, 77))  # 3 s: past the flood
        t0, n = p.START_ACK_STRUCT.unpack(host.command(p.Msg.START_WAVE, wave, 3))
        mark = host.after_reply
        cycles0 = host.sim.harness.cycles
        sent = host.flood(status_frame, FLOOD_MS)
        flood_s = (host.sim.harness.cycles - cycles0) / F_CPU
        host.drain(1500)
        after = p.unpack_status(host.command(p.Msg.STATUS, b"", 4))
        stats = host.sim.harness.stats()
    finally:
        host.close()
    frames = host.frames[mark:]
    assert stats.boots == 1  # no reboot: one start at the reset vector (the power-on)
    # The link was full: 8-byte frames back to back at 1 000 000 baud 8N1 are 12 500 a
    # second. The simulated UART takes the next byte 10 us after the device read the last
    # (a real one would not wait), so its interrupts' latency costs a few per cent.
    assert sent / flood_s > 0.93 * BAUD / 10 / 8

    # Nor any sign of one: device seqs and uptime never restart.
    seqs = [f.seq for f in host.frames]
    assert all((b - a) & 0xFFFF == 1 for a, b in itertools.pairwise(seqs))
    acks = [p.unpack_ack(f.payload) for f in frames if f.type == p.Msg.ACK]
    uptimes = [p.unpack_status(d).uptime_us for t, _s, d in acks if t == p.Msg.STATUS]
    assert all(b > a for a, b in itertools.pairwise(uptimes))
    assert after.state == p.DeviceState.IDLE and after.last_error == 0

    # The sample stream kept its rate: every sample, on the grid, the wave completed.
    data = [p.DATA_STRUCT.unpack(f.payload) for f in frames if f.type == p.Msg.DATA]
    # 1500 Hz is 666.67 us: the device's stamps are whole microseconds, exact on average
    stamps = np.array([row[0] for row in data], dtype=np.int64)
    grid = t0 + np.arange(n) * 1e6 / rate
    assert stamps.shape == (n,) and np.max(np.abs(stamps - grid)) <= 1.0
    (done,) = [p.unpack_wave_done(f.payload) for f in frames if f.type == p.Msg.WAVE_DONE]
    assert (done.samples, done.reason) == (n, p.WaveEnd.COMPLETED)
    assert not [f for f in frames if f.type in (p.Msg.ERROR, p.Msg.NAK)]

    # Every STATUS frame was answered or counted unanswered (docs/protocol.md, "Flow"), and
    # some answered (a reply is four times a frame's bytes; at 1.5 kHz the samples come first).
    answered = {s for t, s, _d in acks if t == p.Msg.STATUS and s >= FIRST_SEQ}
    counted = after.host_frames_rejected - before.host_frames_rejected
    assert len(answered) + counted == sent
    assert len(answered) > 0.001 * sent

    # The main loop kicked the watchdog (250 ms) at least every quarter of its period (at
    # 1.5 kHz the samples keep it busy for passes of some 7 ms: docs/firmware.md).
    assert stats.max_kick_gap / F_CPU < 0.25 / 4


def test_a_flood_of_sync_pairs_neither_reboots_nor_costs_a_sample() -> None:
    # The parser's worst input: a sync pair every two bytes, each claiming 165 bytes (0xA5),
    # so as many candidate frames open as it keeps. Noise is no valid frame: after 1 s the
    # wave watchdog ends the wave and parks the servo, as for a silent host.
    host = FloodHost()
    try:
        wave = p.pack_wave_start(p.WaveStart(1.0, 0.2, 0.0, 0, 2, 78))  # 2 s at 1 kHz
        t0, _n = p.START_ACK_STRUCT.unpack(host.command(p.Msg.START_WAVE, wave, 1))
        mark = host.after_reply
        host.flood(lambda _i: b"\xa5\x5a" * 8, 1500)
        host.drain(100)
        status = p.unpack_status(host.command(p.Msg.STATUS, b"", 2))
        stats = host.sim.harness.stats()
    finally:
        host.close()
    assert stats.boots == 1
    frames = host.frames[mark:]
    (done,) = [p.unpack_wave_done(f.payload) for f in frames if f.type == p.Msg.WAVE_DONE]
    assert done.reason == p.WaveEnd.WATCHDOG
    assert 1.0 <= ((done.t_end_us - t0) & 0xFFFFFFFF) / 1e6 <= 1.01  # on the device's clock
    data = [p.DATA_STRUCT.unpack(f.payload)[0] for f in frames if f.type == p.Msg.DATA]
    assert data == [(t0 + k * 1000) & 0xFFFFFFFF for k in range(done.samples)]  # no gap
    errors = [p.unpack_error(f.payload)[0] for f in frames if f.type == p.Msg.ERROR]
    assert errors == [p.ErrorCode.WATCHDOG]
    assert (status.state, status.servo_counts) == (p.DeviceState.PARKED, 2048)
    assert status.host_frames_rejected > 0
    assert stats.max_kick_gap / F_CPU < 0.25 / 4
