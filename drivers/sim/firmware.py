"""The rig's microcontroller, in Python: the wire protocol of docs/protocol.md on the twin.

This is the device end of the link, as the firmware on the board would implement it: it
parses host frames, runs the state machine (PARKED, IDLE, WAVE, FAULT), streams DATA frames
at the sample rate while a wave plays, parks the servo when the host falls silent (the
watchdog), on the emergency stop or a servo stall (drivers.sim.wave_events), and injects
the faults a simulated port is asked for. The plant is the twin (or the robot's): a wave's
signals come from ``run_waveform``, converted with the host's own ``RigCalibration``.

Clocks. ``realtime=False`` (the default) makes device time virtual while a wave plays:
samples are produced as fast as the host reads them, stamped ``t0 + k / rate``; the
watchdog, a stall's silence and a disconnection stay on the wall clock in both modes.
Faults sit on the *stream clock* (device seconds of samples produced since the port was
first opened); garbage and drops are drawn per wave from ``(seed, tag, attempt)``; only the
DATA frames are corrupted or dropped, never the replies (docs/protocol.md, section 8).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from drivers import protocol as p
from drivers.calibration import RigCalibration
from drivers.recording import GroundTruth
from drivers.sim.fault_plan import FaultPlan, fault_positions
from drivers.sim.plant_types import Plant, PlantRun
from drivers.sim.wave_events import (
    CAPABILITIES,
    Cut,
    cut_of,
    sample_at,
    sample_flags,
    tare_means,
    wave_of,
)

FIRMWARE_ID = "tentacle-sim-fw 2.0"
MAX_RATE_HZ = 2000
_REFUSED_IN_FAULT = (p.Msg.TARE, p.Msg.SET_RATE, p.Msg.START_WAVE)  # the e-stop held
CHUNK_SAMPLES = 256  # samples generated per refill in virtual time

DATA_FRAME_SIZE = p.DATA_FRAME_DTYPE.itemsize  # the layout is drivers.protocol's


class _Wave:
    """One wave being played: the plant's arrays as counts, and its fault draws."""

    def __init__(
        self,
        start: p.WaveStart,
        run: PlantRun,
        cal: RigCalibration,
        rate_hz: int,
        t0_us: int,
        rng: np.random.Generator,
        faults: FaultPlan,
        events: tuple[int | None, int | None] = (None, None),
    ) -> None:
        self.start = start
        self.truth = run.truth
        self.n = int(np.asarray(run.t_s).shape[0])
        self.rate_hz = rate_hz
        self.t0_us = t0_us
        self.offsets_us = np.rint(np.arange(self.n) * (1e6 / rate_hz)).astype(np.int64)
        self.cmd = cal.servo.to_counts(run.commanded_angle_rad).astype(np.uint16)
        self.meas = cal.servo.to_counts(run.servo_angle_rad).astype(np.uint16)
        # Where the e-stop (events[0]) or a stall after a jam (events[1]) ends it early.
        self.cut: Cut | None = cut_of(self.cmd, self.meas, rate_hz, *events)
        self.n_play = self.n if self.cut is None else self.cut.last + 1
        self.flags = sample_flags(self.n, start.sync_every, self.cut)
        self.pressure = np.clip(np.asarray(run.pressure_counts), 0, 0xFFFF).astype(np.uint16)
        self.load = np.asarray(run.load_counts).astype(np.int32)
        self.position = getattr(run, "position_counts", None)  # the robot's body; None: a tank
        self.next = 0  # next sample index to produce
        self.drop = rng.random(self.n) < faults.drop if faults.drop > 0 else None
        self.garbage_pos = fault_positions(rng, self.n * DATA_FRAME_SIZE, faults.garbage)
        n_hit = self.garbage_pos.shape[0]
        self.garbage_xor = np.asarray(rng.integers(1, 256, size=n_hit, dtype=np.uint8))

    def last_counts(self) -> int:
        return int(self.cmd[max(self.next - 1, 0)]) if self.n else 0


class SimFirmware:
    """The device: feed it host bytes with :meth:`receive`, take its bytes with :meth:`output`.

    Not thread-safe by itself; the simulated port serialises calls with its lock.
    """

    def __init__(
        self,
        plant: Plant,
        calibration: RigCalibration | None = None,
        faults: FaultPlan | None = None,
        realtime: bool = False,
        clock: Callable[[], float] = time.monotonic,
        channels: tuple[str, ...] = ("p1", "p2", "p3"),
    ) -> None:
        self.plant = plant
        self.cal = calibration or RigCalibration()
        self.faults = faults or FaultPlan()
        self.realtime = realtime
        self.clock = clock
        self.channels = channels
        self.cpu_s = 0.0  # thread CPU spent inside the firmware (reported apart from the host)
        self.stream_s = 0.0  # the stream clock: device seconds of samples produced
        self.truths: dict[int, GroundTruth | None] = {}
        self.boots = 0
        self._stall_done = self._disconnect_done = False
        self.gone_until: float | None = None  # wall time the port may reopen; inf = never
        self.disconnected = False
        self._attempts: dict[int, int] = {}
        self._estop_done = self._jam_done = False  # each fires once per port
        self.estop_until = 0.0  # wall time the e-stop input is released
        self.boot()

    # ---- lifecycle --------------------------------------------------------------------

    def boot(self) -> None:
        """Power-on state: parked at neutral, clock and sequence counter from zero."""
        now = self.clock()
        self.state = p.DeviceState.PARKED
        self.servo_counts = int(self.cal.servo.center_counts)
        self.rate_hz = 1000
        self.seq = self.frames_sent = self.host_rejected = self.last_error = 0
        self.wave: _Wave | None = None
        self._parser = p.FrameParser()
        self._out = bytearray()
        self._scheduled: list[tuple[float, bytes]] = []
        self._hold_until = 0.0
        self._clock_base_us = 0
        self._clock_ref = self._last_host = self._wave_wall0 = now
        self._last_cmd: tuple[int, int] | None = None
        self._last_reply = b""
        self.boots += 1

    def disconnect(self, now: float) -> None:
        """The USB device vanishes; a USB-powered board loses power and reboots on return."""
        self.disconnected = True
        r = self.faults.reconnect_after_s
        self.gone_until = math.inf if r is None else now + r
        self.wave = None

    def try_reconnect(self) -> bool:
        now = self.clock()
        if not self.disconnected:
            return True
        if self.gone_until is not None and now >= self.gone_until:
            self.disconnected = False
            self.gone_until = None
            self.boot()
            return True
        return False

    # ---- clocks -----------------------------------------------------------------------

    def device_us(self, now: float) -> int:
        """The device's microsecond clock (unwrapped; frames carry it modulo 2**32)."""
        if self.wave is not None and not self.realtime:
            w = self.wave
            k = max(w.next - 1, 0)
            return w.t0_us + int(w.offsets_us[k]) if w.n else w.t0_us
        return self._clock_base_us + int((now - self._clock_ref) * 1e6)

    def _rebase_clock(self, now: float, device_us: int) -> None:
        self._clock_base_us = device_us
        self._clock_ref = now

    # ---- output -------------------------------------------------------------------------

    def _emit(self, msg_type: int, payload: bytes = b"") -> bytes:
        frame = p.encode_frame(msg_type, self.seq, payload)
        self.seq = (self.seq + 1) & 0xFFFF
        self.frames_sent += 1
        self._out += frame
        return frame

    def output(self, want: int) -> bytes:
        """Bytes the device has sent by now, up to ``want`` (refilling in virtual time)."""
        t_cpu = time.thread_time()
        try:
            now = self.clock()
            self._tick(now)
            if self.disconnected or now < self._hold_until:
                return b""
            if self.wave is not None and len(self._out) < want:
                self._produce(now, want)
            if self.disconnected or now < self._hold_until:
                return b""
            chunk = bytes(self._out[:want])
            del self._out[:want]
            return chunk
        finally:
            self.cpu_s += time.thread_time() - t_cpu

    def discard_output(self) -> None:
        """The host flushed its input buffer: what was in flight is gone."""
        self._out.clear()

    def pending(self) -> int:
        """How many bytes a read could return now (pyserial's ``in_waiting``)."""
        t_cpu = time.thread_time()
        try:
            now = self.clock()
            self._tick(now)
            if self.disconnected or now < self._hold_until:
                return 0
            if self.wave is not None and len(self._out) < CHUNK_SAMPLES * DATA_FRAME_SIZE:
                self._produce(now, CHUNK_SAMPLES * DATA_FRAME_SIZE)
            if self.disconnected or now < self._hold_until:
                return 0
            return len(self._out)
        finally:
            self.cpu_s += time.thread_time() - t_cpu

    def _tick(self, now: float) -> None:
        if self.disconnected:
            return
        if self._scheduled:
            due = [item for item in self._scheduled if item[0] <= now]
            if due:
                self._scheduled = [item for item in self._scheduled if item[0] > now]
                for _, payload_frame in due:
                    self._out += payload_frame
        if self.state == p.DeviceState.FAULT and now >= self.estop_until:
            self.state = p.DeviceState.PARKED  # the e-stop released: it clears by itself
        moving = self.state in (p.DeviceState.WAVE, p.DeviceState.TARING)
        if moving and now - self._last_host > p.WATCHDOG_S:
            self._end_wave(p.WaveEnd.WATCHDOG, now)
            self.last_error = p.ErrorCode.WATCHDOG
            self._emit(
                p.Msg.ERROR,
                p.pack_error(p.ErrorCode.WATCHDOG, "host silent: wave aborted, servo parked"),
            )
            self._park(now)

    def _produce(self, now: float, want_bytes: int) -> None:
        """Produce the wave's next samples: as many as asked (virtual) or as are due (real)."""
        w = self.wave
        assert w is not None
        if self.realtime:
            due = min(w.n_play, int((now - self._wave_wall0) * w.rate_hz) + 1)
        else:
            due = min(w.n_play, w.next + max(1, -(-want_bytes // DATA_FRAME_SIZE)))
        f = self.faults
        while w.next < due and not self.disconnected and now >= self._hold_until:
            stop = due
            stream0 = self.stream_s
            # Stop the batch where a scheduled fault begins, so it hits that exact sample.
            for after in (
                f.stall_after_s if not self._stall_done else None,
                f.disconnect_after_s if not self._disconnect_done else None,
            ):
                if after is not None:
                    k_fault = w.next + max(0, math.ceil((after - stream0) * w.rate_hz - 1e-9))
                    stop = min(stop, k_fault)
            if stop > w.next:
                self._frames(w, w.next, stop)
                self.stream_s += (stop - w.next) / w.rate_hz
                w.next = stop
                continue
            if self._out:
                return  # what was sent before the fault reaches the host first
            if self._fault_due(f.disconnect_after_s, self._disconnect_done):
                self._disconnect_done = True
                self.disconnect(now)
                return
            if self._fault_due(f.stall_after_s, self._stall_done):
                self._stall_done = True
                lost = min(w.n_play - w.next, round(f.stall_for_s * w.rate_hz))
                # The samples of the stall are built and lost: the sequence moves on.
                self.seq = (self.seq + lost) & 0xFFFF
                w.next += lost
                self.stream_s += lost / w.rate_hz
                self._hold_until = now + f.stall_for_s
                # The host gets the stall's silence to notice, then the stream resumes.
                self._last_host = max(self._last_host, self._hold_until)
                return
            break  # no fault is due after all (rounding): produce on the next call
        if w.next >= w.n_play and self.state == p.DeviceState.WAVE:
            self._finish(w, now)

    def _finish(self, w: _Wave, now: float) -> None:
        """The wave's last sample is out: WAVE_DONE; after an e-stop or a stall, parked."""
        cut = w.cut
        if cut is None:
            self._end_wave(p.WaveEnd.COMPLETED, now)
            return
        self._end_wave(cut.reason, now)
        if cut.reason == p.WaveEnd.ESTOP:
            self._estop_done = True
        else:
            self._jam_done = True
        self.last_error = cut.code
        self._emit(p.Msg.ERROR, p.pack_error(cut.code, cut.text))
        self._park(now)
        if cut.reason == p.WaveEnd.ESTOP:
            self.state = p.DeviceState.FAULT
            self.estop_until = now + self.faults.estop_for_s

    def _fault_due(self, after_s: float | None, done: bool) -> bool:
        return after_s is not None and not done and self.stream_s + 1e-9 >= after_s

    def _frames(self, w: _Wave, k0: int, k1: int) -> None:
        m = k1 - k0
        arr = np.zeros(m, dtype=p.DATA_FRAME_DTYPE)
        arr["sync"] = 0x5AA5
        arr["len"] = p.DATA_STRUCT.size
        arr["type"] = p.Msg.DATA
        arr["seq"] = (self.seq + np.arange(m)) & 0xFFFF
        arr["t_us"] = (w.t0_us + w.offsets_us[k0:k1]) & 0xFFFFFFFF
        arr["cmd"] = w.cmd[k0:k1]
        arr["meas"] = w.meas[k0:k1]
        arr["p"] = w.pressure[k0:k1]
        arr["load"] = w.load[k0:k1]
        arr["flags"] = w.flags[k0:k1]
        arr["position"] = p.POSITION_NOT_AVAILABLE if w.position is None else w.position[k0:k1]
        raw = arr.tobytes()
        crc = p.crc16
        size = DATA_FRAME_SIZE
        arr["crc"] = [crc(raw[i * size + 2 : (i + 1) * size - 2]) for i in range(m)]
        self.seq = (self.seq + m) & 0xFFFF
        self.frames_sent += m
        self.servo_counts = int(w.cmd[k1 - 1])
        if w.garbage_pos.size:
            lo, hi = np.searchsorted(w.garbage_pos, [k0 * size, k1 * size])
            if hi > lo:
                flat = arr.view(np.uint8)
                flat[w.garbage_pos[lo:hi] - k0 * size] ^= w.garbage_xor[lo:hi]
        if w.drop is not None:
            arr = arr[~w.drop[k0:k1]]
        self._out += arr.tobytes()

    # ---- state changes ----------------------------------------------------------------

    def _end_wave(self, reason: p.WaveEnd, now: float) -> None:
        w = self.wave
        if w is None:
            return
        t_end = self.device_us(now)
        self.wave = None
        self.state = p.DeviceState.IDLE
        self.servo_counts = w.last_counts()
        self._rebase_clock(now, t_end if not self.realtime else self.device_us(now))
        self._emit(
            p.Msg.WAVE_DONE,
            p.pack_wave_done(p.WaveDone(w.start.tag, w.next, t_end, int(reason))),
        )

    def _park(self, now: float) -> None:
        self.state = p.DeviceState.PARKED
        self.servo_counts = int(self.cal.servo.center_counts)

    def status(self, now: float) -> p.DeviceStatus:
        return p.DeviceStatus(
            state=self.state,
            last_error=int(self.last_error),
            uptime_us=self.device_us(now),
            servo_counts=self.servo_counts,
            frames_sent=self.frames_sent,
            host_frames_rejected=self.host_rejected,
            rate_hz=self.rate_hz,
            watchdog_ms=int(p.WATCHDOG_S * 1000),
        )

    # ---- input --------------------------------------------------------------------------

    def receive(self, data: bytes) -> None:
        t_cpu = time.thread_time()
        try:
            if self.disconnected:
                return
            before = self._parser.crc_errors
            frames = self._parser.feed(data)
            self.host_rejected += self._parser.crc_errors - before
            for frame in frames:
                now = self.clock()
                self._tick(now)
                self._last_host = now
                self._command(frame, now)
        finally:
            self.cpu_s += time.thread_time() - t_cpu

    def _command(self, frame: p.Frame, now: float) -> None:
        key = (frame.type, frame.seq)
        if key == self._last_cmd:
            # A retry of the command just executed: its reply was lost, send it again.
            self._out += self._last_reply
            return
        mark = len(self._out)
        try:
            self._execute(frame, now)
        except Exception as exc:  # a device never throws into its host: it says NAK, and why
            self.last_error = p.ErrorCode.INTERNAL
            self._nak(frame, p.ErrorCode.INTERNAL, f"{type(exc).__name__}: {exc}")
        self._last_cmd = key
        self._last_reply = bytes(self._out[mark:])

    def _ack(self, frame: p.Frame, data: bytes = b"") -> None:
        self._emit(p.Msg.ACK, p.pack_ack(frame.type, frame.seq, data))

    def _nak(self, frame: p.Frame, code: p.ErrorCode, text: str) -> None:
        self._emit(p.Msg.NAK, p.pack_nak(frame.type, frame.seq, int(code), text))

    def _execute(self, frame: p.Frame, now: float) -> None:
        t, pl = frame.type, frame.payload
        expected = p.COMMAND_PAYLOAD_SIZE
        if t not in expected:
            self._nak(frame, p.ErrorCode.UNKNOWN_COMMAND, f"unknown command type 0x{t:02x}")
            return
        if len(pl) != expected[t]:
            self._nak(frame, p.ErrorCode.BAD_LENGTH, f"payload {len(pl)} != {expected[t]} bytes")
            return
        busy = self.state in (p.DeviceState.WAVE, p.DeviceState.TARING)
        if self.state == p.DeviceState.FAULT and t in _REFUSED_IN_FAULT:
            self._nak(frame, p.ErrorCode.ESTOP, "emergency stop asserted: release it first")
        elif t == p.Msg.IDENTIFY:
            bits = self.cal.pressure.adc_bits
            extra = getattr(self.plant, "capabilities", 0)  # the robot: its position channel
            ident = p.Identity(p.PROTOCOL_VERSION, bits, MAX_RATE_HZ, self.channels, FIRMWARE_ID,
                               CAPABILITIES | extra, getattr(self.plant, "servos", 1))  # fmt: skip
            self._ack(frame, p.pack_identity(ident))
        elif t in (p.Msg.STATUS, p.Msg.HEARTBEAT):
            self._ack(frame, p.pack_status(self.status(now)))
        elif t == p.Msg.SET_RATE:
            (rate,) = p.RATE_STRUCT.unpack(pl)
            if busy:
                self._nak(frame, p.ErrorCode.BUSY, "cannot change the rate during a wave")
            elif not 1 <= rate <= MAX_RATE_HZ:
                self._nak(frame, p.ErrorCode.BAD_ARGUMENT, f"rate {rate} Hz not in 1..2000")
            else:
                self.rate_hz = rate
                self._ack(frame)
        elif t == p.Msg.TARE:
            self._tare(frame, now, busy)
        elif t == p.Msg.START_WAVE:
            self._start_wave(frame, now, busy)
        elif t == p.Msg.STOP:
            if self.wave is not None:
                self._end_wave(p.WaveEnd.STOPPED, now)
            self._ack(frame)
        elif t == p.Msg.PARK:
            if self.wave is not None:
                self._end_wave(p.WaveEnd.PARKED, now)
            self._park(now)
            if now < self.estop_until:  # parked already; the input still holds it in FAULT
                self.state = p.DeviceState.FAULT
            self._ack(frame)

    def _tare(self, frame: p.Frame, now: float, busy: bool) -> None:
        tag, samples = p.TARE_STRUCT.unpack(frame.payload)
        if busy:
            self._nak(frame, p.ErrorCode.BUSY, "cannot tare during a wave")
            return
        if samples < 1:
            self._nak(frame, p.ErrorCode.BAD_ARGUMENT, "tare needs at least one sample")
            return
        means = tare_means(self.plant, self.rate_hz, tag, samples)
        self._last_host = max(self._last_host, self.clock())
        data = p.pack_ack(frame.type, frame.seq, p.TARE_ACK_STRUCT.pack(*means))
        reply = p.encode_frame(p.Msg.ACK, self.seq, data)
        self.seq = (self.seq + 1) & 0xFFFF
        self.frames_sent += 1
        if self.realtime:
            self._scheduled.append((now + samples / self.rate_hz, reply))
        else:
            self._out += reply

    def _start_wave(self, frame: p.Frame, now: float, busy: bool) -> None:
        ws = p.unpack_wave_start(frame.payload)
        if busy:
            self._nak(frame, p.ErrorCode.BUSY, "a wave is already playing")
            return
        waveform = wave_of(ws)
        if isinstance(waveform, str):
            self._nak(frame, p.ErrorCode.BAD_ARGUMENT, waveform)
            return
        attempt = self._attempts.get(ws.tag, 0)
        self._attempts[ws.tag] = attempt + 1
        run = self.plant.run_waveform(waveform, float(self.rate_hz), ws.tag)
        rng = np.random.default_rng([self.faults.seed, ws.tag, attempt])
        now = self.clock()  # the physics took wall time; the host was not silent meanwhile
        self._last_host = now
        t0 = self.device_us(now)
        f, rate = self.faults, self.rate_hz
        events = (
            sample_at(f.estop_after_s, self._estop_done, self.stream_s, rate),
            sample_at(f.jam_after_s, self._jam_done, self.stream_s, rate),
        )
        self.wave = _Wave(ws, run, self.cal, rate, t0, rng, f, events)
        self.truths[ws.tag] = self.wave.truth
        self._wave_wall0 = now
        self.state = p.DeviceState.WAVE
        self._ack(frame, p.START_ACK_STRUCT.pack(t0 & 0xFFFFFFFF, self.wave.n))
        if self.wave.n == 0:
            self._end_wave(p.WaveEnd.COMPLETED, now)
