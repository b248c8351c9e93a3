"""The host's end of the link: frames in from the reader thread, filed where the caller waits.

:class:`RigLink` is a pyserial ``serial.threaded.Protocol`` in the manner of pyserial's
``Packetizer``: it owns the byte buffer and the frame parser (``drivers.protocol``); the
reader thread hands it raw bytes (``data_received``), and each complete frame goes to the
handler of its type: a reply is filed under its command (type, seq) for the thread that
sent the command, a DATA sample into the capture of the wave being played, WAVE_DONE and
ERROR frames beside it. Everything is guarded by one condition variable, notified after
every batch of frames, that :class:`drivers.rig.SerialRig` waits on.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from serial import threaded

from drivers import protocol as p


class Capture:
    """The samples of the wave being played, filled by the reader thread."""

    def __init__(self, tag: int) -> None:
        self.tag = tag
        self.data = bytearray()
        self.received = 0
        self.done: p.WaveDone | None = None
        self.last_data_wall = time.monotonic()


class RigReader(threaded.ReaderThread):
    """pyserial's reader thread, except that *every* exception ends it through the link's
    ``connection_lost``: pyserial's own reports only a ``SerialException`` from ``read``
    there; anything else raised by a port's ``read`` escapes and ends the thread silently,
    leaving the caller to wait on a reader that is gone."""

    def run(self) -> None:
        try:
            super().run()
        except Exception as exc:
            self.alive = False
            protocol = self.protocol
            if protocol is not None:
                protocol.connection_lost(exc)


class RigLink(threaded.Protocol):
    """Frame parser and dispatch for one rig; the same object across reconnects.

    ``on_lost`` is called (on the reader thread) when the reader ends.
    """

    def __init__(self, on_lost: Callable[[BaseException | None], None]) -> None:
        self.parser = p.FrameParser()
        self.cv = threading.Condition()
        self.replies: dict[tuple[int, int], p.Frame] = {}  # (command type, seq) -> reply
        self.device_errors: list[tuple[int, str]] = []
        self.capture: Capture | None = None
        self.frames_lost = 0  # device sequence gaps over the session (any frame type)
        self.protocol_errors = 0  # CRC-valid frames of unknown type or bad size
        self.data_size = p.DATA_STRUCT.size  # the DATA payload the device sends (IDENTIFY)
        self.reader_cpu_s = 0.0
        self._last_device_seq: int | None = None
        self._cpu0 = 0.0
        self._on_lost = on_lost
        self._handlers: dict[int, Callable[[p.Frame, float], None]] = {
            p.Msg.DATA: self._on_data,
            p.Msg.ACK: self._on_reply,
            p.Msg.NAK: self._on_reply,
            p.Msg.WAVE_DONE: self._on_wave_done,
            p.Msg.ERROR: self._on_error,
        }

    # ---- serial.threaded.Protocol -----------------------------------------------------

    def connection_made(self, transport: threaded.ReaderThread) -> None:
        self._cpu0 = time.thread_time()

    def data_received(self, data: bytes) -> None:
        self.handle_frames(self.parser.feed(data))

    def connection_lost(self, exc: BaseException | None) -> None:
        self.reader_cpu_s += time.thread_time() - self._cpu0
        self._on_lost(exc)

    # ---- the caller's side ------------------------------------------------------------

    def reset(self) -> None:
        """After a reconnect: no half frame, no sequence to continue, no stale reply."""
        self.parser.reset()
        self._last_device_seq = None
        with self.cv:
            self.replies.clear()

    def await_reply(
        self, key: tuple[int, int], wait_s: float, lost: threading.Event
    ) -> p.Frame | None:
        """The reply filed under ``key`` within ``wait_s``; None on a timeout or a lost link."""
        deadline = time.monotonic() + wait_s
        with self.cv:
            while key not in self.replies and not lost.is_set():
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self.cv.wait(left)
            return self.replies.pop(key, None)

    # ---- dispatch ---------------------------------------------------------------------

    def handle_frames(self, frames: list[p.Frame]) -> None:
        """File each frame with the handler of its type (unknown types are counted)."""
        if not frames:
            return
        now = time.monotonic()
        with self.cv:
            for f in frames:
                if self._last_device_seq is not None:
                    self.frames_lost += (f.seq - self._last_device_seq - 1) & 0xFFFF
                self._last_device_seq = f.seq
                self._handlers.get(f.type, self._on_unknown)(f, now)
            self.cv.notify_all()

    def _on_data(self, f: p.Frame, now: float) -> None:
        cap = self.capture
        if len(f.payload) != self.data_size:
            self.protocol_errors += 1
        elif cap is not None and cap.done is None:
            cap.data += f.payload
            if self.data_size == p.DATA_V1_STRUCT.size:  # a version-1 sample, as a v2 one
                cap.data += p.DATA_V1_PADDING
            cap.received += 1
            cap.last_data_wall = now

    def _on_reply(self, f: p.Frame, now: float) -> None:
        try:
            cmd_type, cmd_seq, _ = p.unpack_ack(f.payload)
        except ValueError:
            self.protocol_errors += 1
            return
        if cmd_type != p.Msg.HEARTBEAT:  # nobody waits for those
            self.replies[(cmd_type, cmd_seq)] = f

    def _on_wave_done(self, f: p.Frame, now: float) -> None:
        try:
            done = p.unpack_wave_done(f.payload)
        except ValueError:
            self.protocol_errors += 1
            return
        cap = self.capture
        if cap is not None and done.tag == cap.tag:
            cap.done = done

    def _on_error(self, f: p.Frame, now: float) -> None:
        try:
            self.device_errors.append(p.unpack_error(f.payload))
        except ValueError:
            self.protocol_errors += 1

    def _on_unknown(self, f: p.Frame, now: float) -> None:
        self.protocol_errors += 1
