"""The host's serial rig driver: configure, start, watch and record a trial over pyserial.

:class:`SerialRig` speaks docs/protocol.md to the rig's microcontroller (or to the
simulated firmware behind ``sim://``). A reader thread (pyserial's
``serial.threaded.ReaderThread``) reads the port and feeds the streaming parser; the calling
thread sends commands and waits on the replies with timeouts. Real-time work, the wave and
the sampling clock, stays on the device; the Recording is built from the device's own
timestamps.

Faults are kept apart and each reported, never turned into quiet numbers: a stall (no
frame within ``stall_timeout_s``) makes the trial invalid, silence past ``stall_abort_s``
raises :class:`StallError`; corrupt data is skipped and counted, the samples it cost as
dropped; a trial missing too many samples, or too long a run of them, is invalid with the
reason (docs/protocol.md, "What counts as a valid recording"); a vanished port is reopened
with backoff, past ``reconnect_budget_s`` :class:`PortLostError` is raised.

The servo is parked on every exit path of :meth:`SerialRig.run` and on :meth:`close`
(also from ``with``): exceptions, KeyboardInterrupt, normal ends. Where the port itself is
gone the device's watchdog parks it (docs/protocol.md).
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
from collections.abc import Callable
from types import TracebackType

import serial
from serial import threaded
from serial.serialutil import SerialException

from drivers import protocol as p
from drivers.calibration import RigCalibration
from drivers.errors import ProtocolError, ReaderFailedError, RigError, StallError
from drivers.limits import SafetyLimits
from drivers.recording import PRESSURE_CHANNELS, Recording
from drivers.rig_link import Capture, RigLink, RigReader
from drivers.rig_port import check_identity, open_port, reopen
from drivers.rig_recording import build_recording, end_reasons, longest_gap
from drivers.rig_settings import RigSettings, SerialLike, TareResult, check_trial_index
from drivers.rig_wave import device_error, raise_if_cut, wave_start
from drivers.waveform import Waveform

log = logging.getLogger(__name__)

# pyserial looks up ``sim://`` as drivers.sim.protocol_sim (module imported on first use).
if "drivers.sim" not in serial.protocol_handler_packages:
    serial.protocol_handler_packages.append("drivers.sim")

DATA_DTYPE = p.DATA_DTYPE  # one DATA sample as a numpy record (drivers.protocol)
__all__ = ["DATA_DTYPE", "RigSettings", "SerialLike", "SerialRig", "TareResult", "longest_gap"]


class SerialRig:
    """The rig over a serial port. ``port`` is a URL/device path or an open pyserial-like port.

    The constructor opens the port, starts the reader thread and does the handshake
    (IDENTIFY, version and calibration check, SET_RATE). Use it as a context manager.
    """

    def __init__(
        self,
        port: str | SerialLike,
        calibration: RigCalibration | None = None,
        limits: SafetyLimits | None = None,
        settings: RigSettings | None = None,
        *,
        length_m: float = 0.22,
        channels: tuple[str, ...] = PRESSURE_CHANNELS,
        adc_bits_from_device: bool = False,
    ) -> None:
        self._adc_from_device = adc_bits_from_device or calibration is None
        self.calibration = calibration or RigCalibration()
        self.limits = limits or SafetyLimits()
        self.settings = settings or RigSettings()
        self.length_m = length_m
        self.channels = channels
        self._load_cal = self.calibration.load
        self._tared = self.calibration.load.offset_counts != 0.0
        self._port, self.source = open_port(port, self.settings.baudrate)
        # The frame parser and dispatch (pyserial's Packetizer pattern): the reader thread
        # feeds it bytes; it files replies, samples and device errors under its lock.
        self._link = RigLink(self._link_lost)
        self._cv = self._link.cv
        self._seq = 0
        self.reconnects = 0
        self._lost = threading.Event()
        self._stop = threading.Event()
        self._reader: threaded.ReaderThread | None = None
        self._reader_failure: Exception | None = None  # what killed the reader thread
        self._in_reconnect = False
        self._closed = False
        self.identity: p.Identity | None = None
        self._start_reader()
        try:
            self._handshake()
        except BaseException:
            self._shutdown_port()
            raise

    # ---- counters over the session (kept by the link) ---------------------------------

    @property
    def frames_lost(self) -> int:
        """Device sequence gaps over the session (any frame type)."""
        return self._link.frames_lost

    @property
    def protocol_errors(self) -> int:
        """CRC-valid frames of unknown type or bad size."""
        return self._link.protocol_errors

    @property
    def reader_cpu_s(self) -> float:
        """CPU time the reader thread spent (summed over its restarts)."""
        return self._link.reader_cpu_s

    # ---- context manager --------------------------------------------------------------

    def __enter__(self) -> SerialRig:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # ---- public API -------------------------------------------------------------------

    def identify(self) -> p.Identity:
        """Ask the device who it is; refuse a protocol version or a layout we cannot read."""
        data = self._command(p.Msg.IDENTIFY)
        try:
            ident = p.unpack_identity(data)
        except ValueError as exc:
            raise ProtocolError(f"malformed IDENTIFY reply: {exc}") from exc
        if self._adc_from_device:  # what the device reports of itself is never assumed
            self.calibration = self.calibration.with_adc_bits(ident.adc_bits)
        check_identity(ident, self.channels, self.calibration, self.settings)
        self.identity = ident
        self._link.data_size = p.data_size(ident.protocol_version)
        return ident

    def status(self) -> p.DeviceStatus:
        data = self._command(p.Msg.STATUS)
        try:
            return p.unpack_status(data)
        except ValueError as exc:
            raise ProtocolError(f"malformed STATUS reply: {exc}") from exc

    def tare(self, trial_index: int = 0) -> TareResult:
        """Zero the load cell at rest: the mean of ``tare_samples`` becomes its offset."""
        check_trial_index(trial_index)
        n = self.settings.tare_samples
        wait = self.settings.command_timeout_s + n / self.settings.sample_rate_hz
        data = self._command(p.Msg.TARE, p.TARE_STRUCT.pack(int(trial_index), n), wait)
        if len(data) != p.TARE_ACK_STRUCT.size:
            raise ProtocolError(
                f"TARE reply of {len(data)} bytes, expected {p.TARE_ACK_STRUCT.size}"
            )
        load, *pressure = p.TARE_ACK_STRUCT.unpack(data)
        if not all(math.isfinite(v) for v in (load, *pressure)):
            raise ProtocolError(f"TARE reply holds non-finite values {load, pressure}")
        self._load_cal = self._load_cal.tared(load)
        self._tared = True
        kpa = tuple(float(v) for v in self.calibration.pressure.to_kpa(pressure))
        return TareResult(float(load), kpa)

    def use_load_scale(self, counts_per_newton: float) -> None:
        """Convert load counts with this scale from now on (``calibration`` is as given)."""
        self._load_cal = self._load_cal.with_scale(counts_per_newton)  # a tare keeps it

    def park(self) -> None:
        """Stop any wave and move the servo to neutral (0 rad)."""
        self._command(p.Msg.PARK)

    def check_waveform(self, waveform: Waveform) -> None:
        """Raise SafetyLimitError naming the limit the waveform breaks (nothing is sent)."""
        self.limits.check(waveform)

    def run(
        self,
        waveform: Waveform,
        trial_index: int = 0,
        *,
        abort_check: Callable[[], None] | None = None,
        sync_every: int = 0,
    ) -> Recording:
        """Play ``waveform`` and record it. The servo is parked however this returns.

        ``abort_check`` is called on every pass of the wait for data (at least twice per
        heartbeat interval) and stops the wave by raising: the caller's own abort flag is
        honoured mid-wave even where the exception its signal handler raised was lost.
        ``sync_every`` N > 0 lights the device's sync output at samples 0, N, 2N, ...
        (protocol v2; the recording's ``sample_flags`` show where). A wave cut by the
        emergency stop or a servo stall raises EmergencyStopError / ServoStallError, the
        recording (invalid, its reasons saying so) in the error's ``recording``.
        """
        check_trial_index(trial_index)
        self.check_waveform(waveform)  # before anything goes on the wire
        if self._closed:
            raise RigError("run() on a closed rig")
        start, version = wave_start(waveform, trial_index, sync_every, self.identity)
        try:
            recording = self._run(waveform, start, version, abort_check)
        except BaseException:
            self._park_quietly()
            raise
        if self.settings.park_after_run:
            self.park()
        return recording

    def reconnect(self) -> None:
        """Reopen the port and redo the handshake (after the rig was lost or fell silent).

        The same port object is reopened, so a device that is still gone stays gone: this
        raises PortLostError past ``reconnect_budget_s``, or StallError if nothing answers.
        """
        if self._closed:
            raise RigError("reconnect() on a closed rig")
        self._lost.set()  # whatever the reader thinks, the link is to be rebuilt
        self._reconnect()

    def close(self) -> None:
        """Park the servo, stop the reader thread and close the port (idempotent)."""
        if self._closed:
            return
        try:
            self._park_quietly()
        finally:
            self._closed = True
            self._shutdown_port()

    # ---- the trial --------------------------------------------------------------------

    def _run(
        self,
        waveform: Waveform,
        start: p.WaveStart,
        version: int,
        abort_check: Callable[[], None] | None,
    ) -> Recording:
        parser = self._link.parser
        crc0, resync0, reconnect0 = parser.crc_errors, parser.resyncs, self.reconnects
        capture = Capture(start.tag)
        with self._cv:
            self._link.capture = capture
            self._link.device_errors.clear()
        try:
            ack = self._command(p.Msg.START_WAVE, p.pack_wave_start(start, version))
            if len(ack) != p.START_ACK_STRUCT.size:
                raise ProtocolError(f"START_WAVE reply of {len(ack)} bytes")
            t0_us, n_expected = p.START_ACK_STRUCT.unpack(ack)
            reasons, stalls = self._watch(capture, n_expected, abort_check)
        finally:
            with self._cv:
                self._link.capture = None
        errors = list(self._link.device_errors)
        reasons += end_reasons(capture.done, errors, stalls, self.settings.stall_timeout_s)
        recording = self._build(
            waveform,
            capture,
            t0_us,
            n_expected,
            reasons,
            stalls=stalls,
            crc_errors=parser.crc_errors - crc0,
            resyncs=parser.resyncs - resync0,
            reconnects=self.reconnects - reconnect0,
        )
        raise_if_cut(capture.done, errors, recording)
        return recording

    def _watch(
        self, capture: Capture, n_expected: int, abort_check: Callable[[], None] | None
    ) -> tuple[list[str], int]:
        """Wait for the wave's end, sending heartbeats and counting stalls.

        Returns the reasons the trial is already invalid for, and the number of stalls;
        raises for a device error, a silence past ``stall_abort_s`` or a caller's abort.
        """
        s = self.settings
        capture.last_data_wall = time.monotonic()
        next_beat = time.monotonic() + s.heartbeat_interval_s
        stalls, in_stall = 0, False
        while True:
            with self._cv:
                self._cv.wait(min(s.heartbeat_interval_s, s.stall_timeout_s) / 2)
                done = capture.done
                errors = list(self._link.device_errors)
            self._check_reader()
            if abort_check is not None:
                abort_check()
            if done is not None:
                return [], stalls
            if self._lost.is_set():
                self._reconnect()
                return ["the port vanished mid-trial and came back: wave aborted"], stalls
            fatal = [e for e in errors if e[0] not in (p.ErrorCode.OVERRUN,)]
            if fatal and capture.done is None:
                raise device_error(*fatal[0])
            now = time.monotonic()
            if now >= next_beat:
                self._send(p.Msg.HEARTBEAT)
                next_beat = now + s.heartbeat_interval_s
            silence = now - capture.last_data_wall
            if silence > s.stall_timeout_s and self._bytes_waiting():
                continue  # the reader is behind (a busy host), the device is not silent
            if silence > s.stall_timeout_s and not in_stall:
                stalls += 1
                in_stall = True
            elif silence <= s.stall_timeout_s:
                in_stall = False
            if silence > s.stall_abort_s:
                self._silent_device(capture, silence, n_expected)
                return ["WAVE_DONE never arrived; the device had ended the wave"], stalls

    def _silent_device(self, capture: Capture, silence: float, n_expected: int) -> None:
        """Past ``stall_abort_s``: ask the device; if no wave plays, only WAVE_DONE was lost
        (this returns), else raise StallError."""
        try:
            state: p.DeviceState | None = self.status().state
        except StallError:
            state = None
        if capture.done is None and state not in (None, p.DeviceState.WAVE):
            return
        raise StallError(
            f"no data from the rig for {silence:.2f} s during a wave "
            f"(stall_abort_s={self.settings.stall_abort_s}); {capture.received} of "
            f"{n_expected} samples received",
            samples_received=capture.received,
        )

    def _build(
        self,
        waveform: Waveform,
        capture: Capture,
        t0_us: int,
        n_expected: int,
        reasons: list[str],
        **counts: int,
    ) -> Recording:
        truth_of = getattr(self._port, "tentacle_truth", None)
        return build_recording(
            bytes(capture.data),
            waveform,
            t0_us,
            n_expected,
            reasons,
            settings=self.settings,
            calibration=self.calibration,
            load_calibration=self._load_cal,
            tared=self._tared,
            truth=truth_of(capture.tag) if callable(truth_of) else None,
            length_m=self.length_m,
            channels=self.channels,
            source=self.source,
            counts=counts,
        )

    # ---- commands ---------------------------------------------------------------------

    def _handshake(self) -> None:
        self.identify()
        self._command(p.Msg.SET_RATE, p.RATE_STRUCT.pack(self.settings.sample_rate_hz))

    def _send(self, msg: p.Msg, payload: bytes = b"", seq: int | None = None) -> int:
        if seq is None:
            seq = self._seq
            self._seq = (self._seq + 1) & 0xFFFF
        try:
            self._port.write(p.encode_frame(msg, seq, payload))
        except (SerialException, OSError) as exc:
            log.warning("write to the rig failed: %s", exc)
            self._lost.set()
        return seq

    def _command(self, msg: p.Msg, payload: bytes = b"", timeout: float | None = None) -> bytes:
        """Send a command and return its ACK data; retried with the same seq (deduplicated)."""
        s = self.settings
        wait = s.command_timeout_s if timeout is None else timeout
        seq = self._seq
        self._seq = (self._seq + 1) & 0xFFFF
        key = (int(msg), seq)
        with self._cv:
            self._link.replies.pop(key, None)  # a stale reply from 65536 commands ago is not ours
        for _ in range(s.command_retries):
            self._check_reader()
            if self._lost.is_set():
                self._reconnect()
            self._send(msg, payload, seq)
            reply = self._link.await_reply(key, wait, self._lost)
            if reply is None:
                continue
            data = p.unpack_ack(reply.payload)[2]
            if reply.type == p.Msg.NAK:
                try:
                    code, text = p.unpack_error(data)
                except ValueError as exc:
                    raise ProtocolError(f"malformed NAK to {msg.name}: {exc}") from exc
                raise device_error(code, f"{msg.name} refused: {text}")
            return data
        self._check_reader()
        raise StallError(
            f"the rig did not answer {msg.name} in {s.command_retries} tries of {wait:.2f} s"
        )

    def _check_reader(self) -> None:
        """Raise ReaderFailedError once the reader thread has died of an unexpected error."""
        exc = self._reader_failure
        if exc is not None:
            raise ReaderFailedError(
                f"the rig's reader thread failed: {type(exc).__name__}: {exc}"
            ) from exc

    def _bytes_waiting(self) -> bool:
        """Whether the port holds unread bytes (so a silence is ours, not the device's)."""
        try:
            return bool(self._port.in_waiting)
        except (SerialException, OSError):
            return False

    def _park_quietly(self) -> None:
        """Park on an exit path: never raises, so it cannot mask the error being handled."""
        if self._reader_failure is not None and not self._closed:
            # The port itself may still work: PARK goes out, its reply cannot be read.
            self._send(p.Msg.PARK)
            log.warning("PARK sent unacknowledged (the reader thread is dead)")
            return
        if self._closed or self._lost.is_set():
            log.warning("cannot send PARK: the port is gone; the device watchdog parks the servo")
            return
        try:
            self.park()
        except (RigError, SerialException, OSError) as exc:
            log.warning("PARK on exit failed (%s); the device watchdog parks the servo", exc)

    # ---- reader thread ----------------------------------------------------------------

    def _start_reader(self) -> None:
        self._stop.clear()
        self._lost.clear()
        self._reader_failure = None
        self._reader = RigReader(self._port, lambda: self._link)
        self._reader.name = "rig-reader"
        self._reader.start()

    def _stop_reader(self) -> None:
        self._stop.set()
        reader, self._reader = self._reader, None
        if reader is not None and reader is not threading.current_thread():
            with contextlib.suppress(SerialException, OSError):
                reader.stop()  # cancel_read() and join

    def _shutdown_port(self) -> None:
        self._stop_reader()
        with contextlib.suppress(SerialException, OSError):
            self._port.close()

    def _link_lost(self, exc: BaseException | None) -> None:
        """The reader thread ended. Unless we stopped it, the link is gone."""
        if self._stop.is_set():
            return
        if isinstance(exc, Exception) and not isinstance(exc, SerialException | OSError):
            # Not a port that went away but a bug: waiting (or reconnecting) would only see
            # silence, so every waiter raises ReaderFailedError at once (_check_reader).
            log.error("rig reader thread failed", exc_info=exc)
            self._reader_failure = exc
        else:
            log.warning("rig port lost: %s", exc or "port closed")
        self._lost.set()
        with self._cv:
            self._cv.notify_all()

    # ---- reconnect --------------------------------------------------------------------

    def _reconnect(self) -> None:
        """Reopen the vanished port with exponential backoff, or raise PortLostError."""
        if self._in_reconnect:
            return
        self._in_reconnect = True
        try:
            s = self.settings
            self._stop_reader()
            reopen(self._port, s, self.source)
            self.reconnects += 1
            self._link.reset()
            self._start_reader()
        finally:
            self._in_reconnect = False
        # The device may have rebooted: check who answers, and restore the rate.
        self._handshake()
