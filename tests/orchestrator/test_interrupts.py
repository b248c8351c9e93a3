"""The two-stage interrupt guard, driven by real signals sent to this process."""

from __future__ import annotations

import os
import signal
import time

import pytest

from orchestrator.campaign.interrupts import InterruptGuard, TrialAborted


def _deliver(sig: signal.Signals) -> None:
    os.kill(os.getpid(), sig)
    # The handler runs in the main thread at the next bytecode boundary; give it one.
    time.sleep(0.01)


def test_first_sigint_only_requests_a_stop() -> None:
    with InterruptGuard() as guard:
        assert guard.installed
        _deliver(signal.SIGINT)
        assert guard.stop_requested
        assert not guard.abort_requested
        assert guard.exit_code == 130  # 128 + SIGINT(2): the shell's convention
        assert guard.signal_name == "SIGINT"


def test_second_sigint_aborts_at_once() -> None:
    with InterruptGuard() as guard:
        _deliver(signal.SIGINT)
        with pytest.raises(TrialAborted):
            _deliver(signal.SIGINT)
        assert guard.abort_requested


def test_a_second_sigint_inside_a_library_is_raised_at_the_next_poll(
    caplog: pytest.LogCaptureFixture,
) -> None:
    """The handler runs while numpy's own Python code (``apply_along_axis``, installed in
    site-packages) is on the stack above the guard: it raises nothing there (a library's
    Python code may run under its C code: numba's kernels crashed with SIGSEGV on a raise in
    their unpickle callback); ``check_abort``, which the rig and the plan poll, raises it."""
    import logging

    import numpy as np

    with caplog.at_level(logging.WARNING, "tentacle.campaign"), InterruptGuard() as guard:
        _deliver(signal.SIGINT)
        np.apply_along_axis(lambda row: _deliver(signal.SIGINT), 0, np.zeros((1, 1)))
        assert guard.abort_requested  # noted, not raised inside numpy
        assert "aborting the trial once numpy has returned" in caplog.text
        with pytest.raises(TrialAborted):
            guard.check_abort()


def test_sigterm_acts_as_the_first_stage_only() -> None:
    with InterruptGuard() as guard:
        _deliver(signal.SIGTERM)
        _deliver(signal.SIGTERM)  # a repeated TERM never aborts mid-trial
        assert guard.stop_requested and not guard.abort_requested
        assert guard.exit_code == 128 + signal.SIGTERM


def test_abort_is_deferred_until_a_critical_block_ends() -> None:
    steps: list[str] = []
    with InterruptGuard() as guard:
        _deliver(signal.SIGINT)
        with pytest.raises(TrialAborted, match="deferred"), guard.critical():
            _deliver(signal.SIGINT)
            steps.append("commit finished")  # reached: the block was not cut
        assert steps == ["commit finished"]


def test_handlers_are_restored_on_exit() -> None:
    before = signal.getsignal(signal.SIGINT)
    with InterruptGuard():
        assert signal.getsignal(signal.SIGINT) is not before
    assert signal.getsignal(signal.SIGINT) is before


def test_an_abort_lost_in_a_finaliser_is_still_honoured_by_check_abort(
    caplog: pytest.LogCaptureFixture,
) -> None:
    # Python drops an exception raised while a finaliser runs (it goes to
    # sys.unraisablehook, which prints its traceback). A second Ctrl-C whose handler happens
    # to run inside one therefore raises nothing where the runner is; the rig's mid-wave
    # check_abort() still stops. The guard's hook logs it instead of printing a traceback.
    import logging
    import sys

    dropped: list[BaseException | None] = []

    class SignalledWhileFinalised:
        def __del__(self) -> None:
            _deliver(signal.SIGINT)  # the handler runs here, inside __del__

    previous_hook = sys.unraisablehook
    sys.unraisablehook = lambda info: dropped.append(info.exc_value)
    try:
        with caplog.at_level(logging.INFO, "tentacle.campaign"), InterruptGuard() as guard:
            _deliver(signal.SIGINT)
            guard.check_abort()  # one Ctrl-C: a stop request, not an abort
            obj = SignalledWhileFinalised()
            del obj  # CPython finalises at once; the TrialAborted raised in it is dropped
            assert "Ctrl-C landed in a finaliser" in caplog.text
            assert dropped == []  # not passed on to the hook that prints tracebacks
            assert guard.abort_requested
            with pytest.raises(TrialAborted):
                guard.check_abort()
            with guard.critical():
                guard.check_abort()  # never inside a commit
    finally:
        sys.unraisablehook = previous_hook


def test_once_closing_a_second_sigint_is_only_noted() -> None:
    with InterruptGuard() as guard:
        _deliver(signal.SIGINT)
        guard.closing()  # the campaign has ended: parking, storing, closing
        _deliver(signal.SIGINT)  # would have raised TrialAborted before closing()
        assert not guard.abort_requested
        guard.check_abort()
        assert guard.exit_code == 130
