"""The rig's microcontroller, in Python: the wire protocol of docs/protocol.md on the twin.

This is the device end of the link, as the firmware on the board would implement it: it
parses host frames, runs the state machine (PARKED, IDLE, WAVE), streams DATA frames at the
sample rate while a wave plays, parks the servo when the host falls silent (the watchdog),
and injects the faults a simulated port is asked for. The plant is the twin: a wave's
sensor signals come from ``twin.run_waveform`` and are converted to counts with the same
``RigCalibration`` the host uses to convert them back.

Clocks. ``realtime=False`` (the default) makes device time virtual while a wave plays:
samples are produced as fast as the host reads them, stamped ``t0 + k / rate``. Anything
the host lives through on its own clock is kept on the wall clock in both modes: the
watchdog (the host's silence), a stall's silence and a disconnection's absence.

Faults are placed on the *stream clock*, the device seconds of samples produced since the
port was first opened, so a fault hits the same sample whatever the host did in between;
garbage and drops are drawn per wave from ``(seed, tag, attempt)``. Only the sample stream
(DATA frames) is corrupted or dropped; replies to commands are not, so a faulty session can
still be configured (command retries are exercised with scripted byte streams instead).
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
from drivers.waveform import Waveform

FIRMWARE_ID = "tentacle-sim-fw 1.0"
MAX_RATE_HZ = 2000
# The firmware's own last line of defence, far outside any sane request; the host's
# SafetyLimits are the real limits.
HARD_MAX_EXCURSION_RAD = math.radians(90.0)
HARD_MAX_FREQUENCY_HZ = 20.0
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
    ) -> None:
        self.start = start
        self.truth = run.truth
        self.n = int(np.asarray(run.t_s).shape[0])
        self.rate_hz = rate_hz
        self.t0_us = t0_us
        self.offsets_us = np.rint(np.arange(self.n) * (1e6 / rate_hz)).astype(np.int64)
        self.cmd = cal.servo.to_counts(run.commanded_angle_rad).astype(np.uint16)
        self.meas = cal.servo.to_counts(run.servo_angle_rad).astype(np.uint16)
        self.pressure = np.clip(np.asarray(run.pressure_counts), 0, 0xFFFF).astype(np.uint16)
        self.load = np.asarray(run.load_counts).astype(np.int32)
        self.next = 0  # next sample index to produce
        self.drop = rng.random(self.n) < faults.drop if faults.drop > 0 else None
        self.garbage_pos = fault_positions(rng, self.n * DATA_FRAME_SIZE, faults.garbage)
        n_garbage = self.garbage_pos.shape[0]
        self.garbage_xor = np.asarray(rng.integers(1, 256, size=n_garbage, dtype=np.uint8))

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
        self._stall_done = False
        self._disconnect_done = False
        self.gone_until: float | None = None  # wall time the port may reopen; inf = never
        self.disconnected = False
        self._attempts: dict[int, int] = {}
        self.boot()

    # ---- lifecycle --------------------------------------------------------------------

    def boot(self) -> None:
        """Power-on state: parked at neutral, clock and sequence counter from zero."""
        now = self.clock()
        self.state = p.DeviceState.PARKED
        self.servo_counts = int(self.cal.servo.center_counts)
        self.rate_hz = 1000
        self.seq = 0
        self.frames_sent = 0
        self.host_rejected = 0
        self.last_error = 0
        self.wave: _Wave | None = None
        self._parser = p.FrameParser()
        self._out = bytearray()
        self._scheduled: list[tuple[float, bytes]] = []
        self._hold_until = 0.0
        self._clock_base_us = 0
        self._clock_ref = now
        self._last_host = now
        self._last_cmd: tuple[int, int] | None = None
        self._last_reply = b""
        self._wave_wall0 = now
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
            due = min(w.n, int((now - self._wave_wall0) * w.rate_hz) + 1)
        else:
            due = min(w.n, w.next + max(1, -(-want_bytes // DATA_FRAME_SIZE)))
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
                lost = min(w.n - w.next, round(f.stall_for_s * w.rate_hz))
                # The samples of the stall are built and lost: the sequence moves on.
                self.seq = (self.seq + lost) & 0xFFFF
                w.next += lost
                self.stream_s += lost / w.rate_hz
                self._hold_until = now + f.stall_for_s
                # The host gets the stall's silence to notice, then the stream resumes.
                self._last_host = max(self._last_host, self._hold_until)
                return
            break  # no fault is due after all (rounding): produce on the next call
        if w.next >= w.n and self.state == p.DeviceState.WAVE:
            self._end_wave(p.WaveEnd.COMPLETED, now)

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
        expected: dict[int, int] = {
            p.Msg.IDENTIFY: 0,
            p.Msg.TARE: p.TARE_STRUCT.size,
            p.Msg.SET_RATE: p.RATE_STRUCT.size,
            p.Msg.START_WAVE: p.START_WAVE_STRUCT.size,
            p.Msg.STOP: 0,
            p.Msg.PARK: 0,
            p.Msg.STATUS: 0,
            p.Msg.HEARTBEAT: 0,
        }
        if t not in expected:
            self._nak(frame, p.ErrorCode.UNKNOWN_COMMAND, f"unknown command type 0x{t:02x}")
            return
        if len(pl) != expected[t]:
            self._nak(frame, p.ErrorCode.BAD_LENGTH, f"payload {len(pl)} != {expected[t]} bytes")
            return
        busy = self.state in (p.DeviceState.WAVE, p.DeviceState.TARING)
        if t == p.Msg.IDENTIFY:
            bits = self.cal.pressure.adc_bits
            ident = p.Identity(p.PROTOCOL_VERSION, bits, MAX_RATE_HZ, self.channels, FIRMWARE_ID)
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
            self._ack(frame)

    def _tare(self, frame: p.Frame, now: float, busy: bool) -> None:
        tag, samples = p.TARE_STRUCT.unpack(frame.payload)
        if busy:
            self._nak(frame, p.ErrorCode.BUSY, "cannot tare during a wave")
            return
        if samples < 1:
            self._nak(frame, p.ErrorCode.BAD_ARGUMENT, "tare needs at least one sample")
            return
        duration = samples / self.rate_hz
        # The rest signal: a zero-amplitude wave of exactly ``samples`` samples, drawn as a
        # trial index of its own (2**31 + tag) so its noise is not the trial's noise.
        rest = Waveform(1.0 / duration, 0.0, 0.0, warmup_cycles=0, measured_cycles=1)
        run = self.plant.run_waveform(rest, float(self.rate_hz), (1 << 31) + tag)
        load = np.asarray(run.load_counts, dtype=np.float64)[:samples]
        pressure = np.asarray(run.pressure_counts, dtype=np.float64)[:samples]
        self._last_host = max(self._last_host, self.clock())
        reply = p.encode_frame(
            p.Msg.ACK,
            self.seq,
            p.pack_ack(
                frame.type,
                frame.seq,
                p.TARE_ACK_STRUCT.pack(float(load.mean()), *pressure.mean(axis=0).tolist()),
            ),
        )
        self.seq = (self.seq + 1) & 0xFFFF
        self.frames_sent += 1
        if self.realtime:
            self._scheduled.append((now + duration, reply))
        else:
            self._out += reply

    def _start_wave(self, frame: p.Frame, now: float, busy: bool) -> None:
        ws = p.unpack_wave_start(frame.payload)
        if busy:
            self._nak(frame, p.ErrorCode.BUSY, "a wave is already playing")
            return
        values = (ws.frequency_hz, ws.amplitude_rad, ws.offset_rad)
        if not all(math.isfinite(v) for v in values):
            self._nak(frame, p.ErrorCode.BAD_ARGUMENT, "non-finite wave parameter")
            return
        if not 0 < ws.frequency_hz <= HARD_MAX_FREQUENCY_HZ or ws.amplitude_rad < 0:
            self._nak(frame, p.ErrorCode.BAD_ARGUMENT, "frequency or amplitude out of range")
            return
        if abs(ws.offset_rad) + ws.amplitude_rad > HARD_MAX_EXCURSION_RAD:
            self._nak(frame, p.ErrorCode.BAD_ARGUMENT, "excursion beyond the end stops")
            return
        if ws.measured_cycles < 1:
            self._nak(frame, p.ErrorCode.BAD_ARGUMENT, "measured_cycles must be >= 1")
            return
        waveform = Waveform(
            ws.frequency_hz, ws.amplitude_rad, ws.offset_rad, ws.warmup_cycles, ws.measured_cycles
        )
        attempt = self._attempts.get(ws.tag, 0)
        self._attempts[ws.tag] = attempt + 1
        run = self.plant.run_waveform(waveform, float(self.rate_hz), ws.tag)
        rng = np.random.default_rng([self.faults.seed, ws.tag, attempt])
        now = self.clock()  # the physics took wall time; the host was not silent meanwhile
        self._last_host = now
        t0 = self.device_us(now)
        self.wave = _Wave(ws, run, self.cal, self.rate_hz, t0, rng, self.faults)
        self.truths[ws.tag] = self.wave.truth
        self._wave_wall0 = now
        self.state = p.DeviceState.WAVE
        self._ack(frame, p.START_ACK_STRUCT.pack(t0 & 0xFFFFFFFF, self.wave.n))
        if self.wave.n == 0:
            self._end_wave(p.WaveEnd.COMPLETED, now)
