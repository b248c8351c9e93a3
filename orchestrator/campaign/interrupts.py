"""Two-stage Ctrl-C for a running campaign (after Bluesky's SigintHandler and QCoDeS's
DelayedKeyboardInterrupt).

- The first SIGINT, or any SIGTERM, only *requests* a stop: the current trial runs to its end,
  is stored, and the campaign stops cleanly before the next proposal.
- A second SIGINT aborts the trial at once: :class:`TrialAborted` is raised in the main thread
  wherever it is (inside the rig's read loop, typically); the runner then parks the servo and
  marks the trial ``interrupted``. Only where the main thread is inside an installed library
  (numba, torch, ...: ``_library_below``) is nothing raised there: a library's Python code
  may be running under its own C code, which an exception it never raises can crash (it did:
  SIGSEGV inside numba); the abort flag is set, and ``check_abort``, which the rig and the
  trial's plan poll, raises it once the library has returned.
- Inside :meth:`InterruptGuard.critical` (a database commit) the abort is deferred until the
  block ends, so a commit is never cut in half.

Exit status after a user stop is ``128 + signal number`` of the first signal (130 for
Ctrl-C, 143 for SIGTERM), the shell's convention for "ended by a signal".

No Ctrl-C prints a traceback: once the campaign is closing (:meth:`InterruptGuard.closing`)
a press is only noted, an abort raised inside a finaliser (which Python would report with a
traceback) is dropped quietly while the guard is installed (the polled flag still holds
it), and the ``tentacle`` program itself installs :func:`install_program_handler`, which
ignores Ctrl-C once a campaign has ended, while the program closes its files and exits.
"""

from __future__ import annotations

import logging
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from types import FrameType, TracebackType
from typing import Any

log = logging.getLogger("tentacle.campaign")


# This project's own packages: the interrupted frame is ours when it lies in one of them.
_OURS = tuple(
    str(root / name) + os.sep
    for root in dict.fromkeys(
        (Path(__file__).absolute().parents[2], Path(__file__).resolve().parents[2])
    )
    for name in ("orchestrator", "drivers", "estimators")
)
_INSTALLED = (f"{os.sep}site-packages{os.sep}", f"{os.sep}dist-packages{os.sep}")


def _library_below(frame: FrameType | None, entered: FrameType | None = None) -> str | None:
    """The installed package (``numba``) the main thread was interrupted in, or None.

    Walks from the interrupted frame out to the innermost frame of this project's own code
    (or to ``entered``, the frame that entered the guard: what called it, a CLI framework or
    a test runner, is not looked at): a frame of an installed package on the way means a
    library was running, and its Python
    code may have been called from its C code, which need not expect an exception the code
    never raises. numba's compiled kernels do that (they call ``numba.core.serialize.
    _numba_unpickle`` through ``_helperlib.c`` on a first call): an abort raised there killed
    ``tentacle run`` with SIGSEGV (3 in 55 second Ctrl-Cs during the sim rig's tare). The
    standard library's frames (``threading``'s waits, imports) are passed over.
    """
    f = frame
    while f is not None and f is not entered:
        name = f.f_code.co_filename
        if name.startswith(_OURS):
            return None
        if any(part in name for part in _INSTALLED):
            tail = name.split("-packages" + os.sep, 1)[1]
            return tail.split(os.sep, 1)[0].removesuffix(".py")
        f = f.f_back
    return None


class TrialAborted(BaseException):
    """The user asked twice: stop now. A BaseException so no ``except Exception`` swallows it."""


_Handler = Callable[[int, FrameType | None], Any] | int | None
_campaign_ran = False  # a guard was installed in this process (see install_program_handler)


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
        self._closing = False
        self._previous_unraisable: Callable[[Any], Any] | None = None
        self._entered: FrameType | None = None  # the frame of the ``with`` that installed it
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

    def closing(self) -> None:
        """The campaign is over (parking, storing its status, closing): from now on a signal
        is only noted. Aborting what remains would only cut the clean-up short."""
        self._closing = True

    # -- signal plumbing -------------------------------------------------------------------
    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self._closing:
            if self._first_signal is None:
                self._first_signal = signum
            log.info("%s received while closing: nothing left to stop", signal.Signals(signum).name)
            return
        if signum == signal.SIGINT and self._first_signal is not None:
            self._abort_requested = True
            if self._critical_depth:
                self._abort_pending = True  # raised when the commit is done
                return
            library = _library_below(frame, self._entered)
            if library is not None:
                # check_abort raises it at the rig's next poll, once the library has returned.
                log.warning("second SIGINT: aborting the trial once %s has returned", library)
                return
            log.warning("second SIGINT: aborting the trial now")
            raise TrialAborted("aborted by a second Ctrl-C")
        self.request_stop(signum)

    def __enter__(self) -> InterruptGuard:
        global _campaign_ran
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._previous[sig] = signal.signal(sig, self._handle)
            self.installed = True
            _campaign_ran = True
            self._previous_unraisable = sys.unraisablehook
            sys.unraisablehook = self._unraisable
            self._entered = sys._getframe(1)
        return self

    def _unraisable(self, info: Any) -> None:
        """An abort raised inside a finaliser is lost there (``check_abort`` still honours
        it): note it in the log instead of printing its traceback on the user's screen."""
        if isinstance(info.exc_value, TrialAborted | KeyboardInterrupt):
            log.info("Ctrl-C landed in a finaliser (%r); the abort flag holds it", info.object)
            return
        previous = self._previous_unraisable or sys.__unraisablehook__
        previous(info)

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        for sig, previous in self._previous.items():
            signal.signal(sig, previous if previous is not None else signal.SIG_DFL)
        self._previous.clear()
        self._entered = None
        if self._previous_unraisable is not None:
            sys.unraisablehook = self._previous_unraisable
            self._previous_unraisable = None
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


def _program_sigint(signum: int, frame: FrameType | None) -> None:
    if _campaign_ran:
        # The campaign has ended (stored, servo parked); the program only closes its files
        # and exits. A KeyboardInterrupt now would land in SQLAlchemy's or torch's clean-up.
        log.info("SIGINT after the campaign ended: ignored while the program exits")
        return
    raise KeyboardInterrupt


def install_program_handler() -> None:
    """For the ``tentacle`` program, not a library caller: Ctrl-C stops start-up as usual
    (KeyboardInterrupt, exit 130), is handled by the campaign's guard while one runs, and is
    ignored after that, until the process has exited."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, _program_sigint)
