"""A reader thread that dies is a rig fault at once, and every sim:// option that passes
``tentacle check`` runs.

The port here is the real simulated port (drivers.sim.protocol_sim) whose ``read`` is made
to raise an error no port driver documents, once the device is in the state under test;
the reader thread and everything above it are the real ones. The truth is the device's
own state (the simulated firmware's) and the clock: a waiter must hear of the dead reader
within a bound, not after the stall and retry timeouts, and never wait for ever.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from drivers import protocol as p
from drivers.errors import ReaderFailedError, RigError
from drivers.rig import RigSettings, SerialRig
from drivers.sim import protocol_sim
from drivers.waveform import Waveform
from tests.testing.cli import run_tentacle
from tests.testing.dashboard import write_campaign

WAVE = Waveform(2.0, 0.25, 0.125, warmup_cycles=1, measured_cycles=1)  # 1 s of samples
BOUND_S = 20.0  # far above any timeout of these settings, far below "for ever"


class BrokenRead(protocol_sim.Serial):
    """The sim port, whose ``read`` raises a ZeroDivisionError once ``when(firmware)``."""

    def __init__(self, url: str, when: Callable[[Any], bool]) -> None:
        self.when = when
        super().__init__(url)

    def read(self, size: int = 1) -> bytes:
        if self.firmware is not None and self.when(self.firmware):
            raise ZeroDivisionError("a bug in the port driver")
        return super().read(size)


def bounded(fn: Callable[[], Any], limit_s: float = BOUND_S) -> tuple[Any, float]:
    """``fn()``'s result or exception and how long it took; fails if it outlives the bound."""
    out: list[Any] = []

    def call() -> None:
        try:
            out.append(fn())
        except BaseException as exc:
            out.append(exc)

    t0 = time.monotonic()
    thread = threading.Thread(target=call, daemon=True)
    thread.start()
    thread.join(limit_s)
    assert not thread.is_alive(), f"still waiting after {limit_s} s (a dead reader?)"
    return out[0], time.monotonic() - t0


def test_a_reader_dying_mid_wave_is_a_typed_fault_at_once_and_the_servo_parked() -> None:
    port = BrokenRead("sim://dragonskin?seed=1", lambda fw: fw.state == p.DeviceState.WAVE)
    rig = SerialRig(port, settings=RigSettings(stall_abort_s=2.0))
    try:
        result, took = bounded(lambda: rig.run(WAVE, 1))
        assert isinstance(result, ReaderFailedError), result
        assert isinstance(result.__cause__, ZeroDivisionError)
        assert "ZeroDivisionError" in str(result)
        # Sooner than the silence the stall logic would have waited out (stall_abort_s).
        assert took < 2.0
        assert port.firmware is not None
        assert port.firmware.state == p.DeviceState.PARKED  # PARK went out on the way
    finally:
        rig.close()


def test_a_reader_dying_during_the_handshake_is_a_typed_fault() -> None:
    # No reply is ever read: without the fault, three retries would end in a StallError.
    port = BrokenRead("sim://dragonskin?seed=1", lambda fw: True)
    result, took = bounded(lambda: SerialRig(port, settings=RigSettings(command_timeout_s=2.0)))
    assert isinstance(result, ReaderFailedError), result
    assert took < 2.0  # not one command timeout waited


def test_a_reconnect_after_a_dead_reader_gives_a_working_rig() -> None:
    broken = [True]
    port = BrokenRead(
        "sim://dragonskin?seed=1", lambda fw: broken[0] and fw.state == p.DeviceState.WAVE
    )
    with SerialRig(port) as rig:
        result, _ = bounded(lambda: rig.run(WAVE, 1))
        assert isinstance(result, ReaderFailedError), result
        broken[0] = False  # the fault was passing: a reconnect restarts the reader
        rig.reconnect()
        quality = rig.run(WAVE, 2).quality
        # Every sample of the 1 s wave at 1 kHz arrived (the load cell is untared here).
        assert quality.frames_received == quality.frames_expected == 1000


# ------------------------------------------------------------ every option check accepts

# Each option with edge values: zero, small, the largest allowed, huge, negative, not a
# number. A stall or disconnect time only matters with its partner option beside it.
OPTIONS = [
    *(f"seed={v}" for v in ("0", "7", "99999999999999999999", "-1", "x")),
    *(f"{k}={v}" for k in ("garbage", "drop") for v in ("0", "0.5", "0.999", "1", "-0.1", "x")),
    *(f"stall_after={v}" for v in ("0", "0.3", "1e6", "1e7", "1e308", "-1", "nan", "x")),
    *(f"stall_after=0.3&stall_for={v}" for v in ("0", "0.5", "1e6", "1e7", "1e308", "-1")),
    *(f"disconnect_after={v}" for v in ("0", "0.3", "1e6", "1e308", "-1", "inf")),
    *(f"disconnect_after=0.3&reconnect_after={v}" for v in ("0", "0.2", "1e6", "1e308")),
    *(f"realtime={v}" for v in ("0", "1", "2")),
    *(f"estop_after={v}" for v in ("0", "0.3", "1e6", "1e308", "-1", "nan")),
    *(f"estop_after=0.3&estop_for={v}" for v in ("0", "1e6", "1e308", "-1")),
    *(f"jam_after={v}" for v in ("0", "0.3", "1e6", "1e308", "-1", "x")),
]


@pytest.mark.parametrize("option", OPTIONS)
def test_every_sim_option_check_accepts_runs(option: str) -> None:
    url = f"sim://dragonskin?{option}"
    key = option.rpartition("&")[2].partition("=")[0]
    try:
        protocol_sim.parse_sim_url(url)  # what `tentacle check` runs on the rig's port
    except ValueError as exc:
        assert f"option {key}=" in str(exc), exc
        return
    settings = RigSettings(stall_abort_s=1.0, reconnect_budget_s=1.0)

    def one_trial() -> Any:
        with SerialRig(url, settings=settings) as rig:
            return rig.run(WAVE, 1)

    result, _ = bounded(one_trial)
    # A recording (perhaps flagged invalid) or a typed rig fault; never a dead reader.
    assert not isinstance(result, ReaderFailedError), result
    assert isinstance(result, RigError) or hasattr(result, "quality"), repr(result)


@pytest.mark.parametrize(
    "query,option",
    [
        ("&stall_after=0.5&stall_for=1e308", "stall_for"),  # the reader's OverflowError
        ("&stall_after=1e7", "stall_after"),
        ("&disconnect_after=1e9", "disconnect_after"),
    ],
)
def test_check_refuses_a_sim_option_that_cannot_run(
    tmp_path: Path, query: str, option: str
) -> None:
    path = write_campaign(tmp_path, query=query)
    done = run_tentacle("check", str(path), cwd=tmp_path, timeout=120)
    assert done.returncode == 2, done.stderr[-2000:]
    err = " ".join(done.stderr.split())  # rich wraps to the terminal's width
    assert f"{option}=" in err and "at most" in err, err
    assert "Traceback" not in done.stderr
    assert len([line for line in done.stderr.splitlines() if "error:" in line]) == 1
