"""Two-stage Ctrl-C for a running campaign (after Bluesky's SigintHandler and QCoDeS's
DelayedKeyboardInterrupt).

- The first SIGINT, or any SIGTERM, only *requests* a stop: the current trial runs to its end,
  is stored, and the campaign stops cleanly before the next proposal.
- A second SIGINT aborts the trial at once: :class:`TrialAborted` is raised in the main thread
  wherever it is (inside the rig's read loop, typically); the runner then parks the servo and
  marks the trial ``interrupted``.
- Inside :meth:`InterruptGuard.critical` (a database commit) the abort is deferred until the
  block ends, so a commit is never cut in half.

Exit status after a user stop is ``128 + signal number`` of the first signal (130 for
Ctrl-C, 143 for SIGTERM), the shell's convention for "ended by a signal".
"""

from __future__ import annotations

import logging
import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import FrameType, TracebackType
from typing import Any

log = logging.getLogger("tentacle.campaign")


class TrialAborted(BaseException):
    """The user asked twice: stop now. A BaseException so no ``except Exception`` swallows it."""


_Handler = Callable[[int, FrameType | None], Any] | int | None


class InterruptGuard:
    """Installs the two-stage handlers for SIGINT and SIGTERM while in a ``with`` block.

    Outside the main thread signal handlers cannot be installed; the guard then does nothing
    (the process's default behaviour stays), which is what a library caller in a worker wants.
    """

    def __init__(self, on_first: Callable[[str], None] | None = None) -> None:
        self._on_first = on_first
        self._previous: dict[int, _Handler] = {}
        self._first_signal: int | None = None
        self._abort_requested = False
        self._critical_depth = 0
        self._abort_pending = False
        self.installed = False

    # -- state the runner reads ------------------------------------------------------------
    @property
    def stop_requested(self) -> bool:
        return self._first_signal is not None

    @property
    def abort_requested(self) -> bool:
        return self._abort_requested

    def check_abort(self) -> None:
        """Raise :class:`TrialAborted` once a second Ctrl-C has asked for it (outside a
        critical block). The rig polls this mid-wave, so the abort holds even where the
        handler's own raise was lost: Python drops an exception raised by a signal handler
        that happens to run inside a finaliser (``__del__``, a weakref callback)."""
        if self._abort_requested and not self._critical_depth:
            raise TrialAborted("aborted by a second Ctrl-C")

    @property
    def signal_name(self) -> str | None:
        return None if self._first_signal is None else signal.Signals(self._first_signal).name

    @property
    def exit_code(self) -> int:
        """128 + the first signal's number, or 0 when no signal arrived."""
        return 0 if self._first_signal is None else 128 + self._first_signal

    def request_stop(self, signum: int = signal.SIGINT) -> None:
        """What the first signal does; callable directly (e.g. by a budget or a test)."""
        if self._first_signal is None:
            self._first_signal = signum
            name = signal.Signals(signum).name
            log.info("%s received: finishing the current trial, then stopping", name)
            if self._on_first is not None:
                self._on_first(name)

    # -- signal plumbing -------------------------------------------------------------------
    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if signum == signal.SIGINT and self._first_signal is not None:
            self._abort_requested = True
            if self._critical_depth:
                self._abort_pending = True  # raised when the commit is done
                return
            log.warning("second SIGINT: aborting the trial now")
            raise TrialAborted("aborted by a second Ctrl-C")
        self.request_stop(signum)

    def __enter__(self) -> InterruptGuard:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._previous[sig] = signal.signal(sig, self._handle)
            self.installed = True
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        for sig, previous in self._previous.items():
            signal.signal(sig, previous if previous is not None else signal.SIG_DFL)
        self._previous.clear()
        self.installed = False

    @contextmanager
    def critical(self) -> Iterator[None]:
        """A block that a second Ctrl-C must not cut (a DB commit); the abort comes after it."""
        self._critical_depth += 1
        try:
            yield
        finally:
            self._critical_depth -= 1
        if self._critical_depth == 0 and self._abort_pending:
            self._abort_pending = False
            raise TrialAborted("aborted by a second Ctrl-C (deferred until the commit ended)")
