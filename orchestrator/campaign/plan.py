"""A trial as data: a short list of steps interpreted in one place (after Bluesky's plans).

:func:`plan_trial` turns a setting and the campaign's trial protocol into a
:class:`TrialPlan`; :func:`execute` is the only code that turns steps into rig calls. A dry
run or a test can build and read a plan (``plan.describe()``) without any hardware.

A plan has two phases so that the trial is stored as soon as its data exist:
``acquire`` (tare, settle, run the waveform, park) ends with the recording; ``recover``
(rest) runs after the trial has been committed, and is skipped when the campaign stops.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from drivers.recording import Recording
from drivers.waveform import Waveform

if TYPE_CHECKING:
    from orchestrator.protocols import RunsTrials


@dataclass(frozen=True)
class Tare:
    """Zero the load cell with the tentacle at rest (the simulator seeds its noise by trial)."""

    trial_index: int


@dataclass(frozen=True)
class Settle:
    """Wait with the servo at neutral so the water calms (physical time)."""

    seconds: float


@dataclass(frozen=True)
class RunWaveform:
    """Play the wave and record it; ``trial_index`` seeds the simulated physics of trial k."""

    waveform: Waveform
    trial_index: int


@dataclass(frozen=True)
class Park:
    """Bring the servo to neutral and hold it there."""


@dataclass(frozen=True)
class Rest:
    """Pause between trials (physical time); interruptible by a stop request."""

    seconds: float


Step = Tare | Settle | RunWaveform | Park | Rest


@dataclass(frozen=True)
class TrialPlan:
    trial_index: int
    acquire: tuple[Step, ...]
    recover: tuple[Step, ...] = ()

    @property
    def steps(self) -> tuple[Step, ...]:
        return self.acquire + self.recover

    @property
    def physical_seconds(self) -> float:
        """Time the trial spends in the tank: waits plus the wave itself."""
        total = 0.0
        for step in self.steps:
            if isinstance(step, Settle | Rest):
                total += step.seconds
            elif isinstance(step, RunWaveform):
                total += step.waveform.duration_s
        return total

    def describe(self) -> list[str]:
        """One human line per step, for ``tentacle check`` and logs."""
        lines = []
        for step in self.steps:
            if isinstance(step, Tare):
                lines.append("tare the load cell")
            elif isinstance(step, Settle):
                lines.append(f"settle {step.seconds:g} s")
            elif isinstance(step, RunWaveform):
                w = step.waveform
                lines.append(
                    f"run trial {step.trial_index}: {_shape_words(w)} {w.frequency_hz:.4g} Hz, "
                    f"{math.degrees(w.amplitude_rad):.4g} deg, offset "
                    f"{math.degrees(w.offset_rad):.4g} deg, {w.warmup_cycles}+"
                    f"{w.measured_cycles} cycles ({w.duration_s:.3g} s)"
                )
            elif isinstance(step, Park):
                lines.append("park the servo at neutral")
            elif isinstance(step, Rest):
                lines.append(f"rest {step.seconds:g} s")
        return lines


def _shape_words(w: Waveform) -> str:
    return f"asymmetric (rise {w.rise_fraction:.3g})" if w.shape == "asymmetric" else w.shape


def plan_trial(
    trial_index: int,
    frequency_hz: float,
    amplitude_rad: float,
    *,
    offset_rad: float = 0.0,
    shape: str = "triangle",
    rise_fraction: float = 0.5,
    warmup_cycles: int,
    measured_cycles: int,
    tare: bool = True,
    settle_s: float = 0.0,
    rest_s: float = 0.0,
) -> TrialPlan:
    """The standard trial: [tare], [settle], run, park; then [rest]."""
    if trial_index < 0:
        raise ValueError(f"trial_index must be >= 0, got {trial_index}")
    for name, value in (("settle_s", settle_s), ("rest_s", rest_s)):
        if not math.isfinite(value) or value < 0:
            raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    waveform = Waveform(
        frequency_hz=frequency_hz,
        amplitude_rad=amplitude_rad,
        offset_rad=offset_rad,
        warmup_cycles=warmup_cycles,
        measured_cycles=measured_cycles,
        shape=shape,
        rise_fraction=rise_fraction,
    )
    acquire: list[Step] = []
    if tare:
        acquire.append(Tare(trial_index))
    if settle_s > 0:
        acquire.append(Settle(settle_s))
    acquire += [RunWaveform(waveform, trial_index), Park()]
    recover: tuple[Step, ...] = (Rest(rest_s),) if rest_s > 0 else ()
    return TrialPlan(trial_index, tuple(acquire), recover)


@dataclass
class StepTimes:
    """Wall seconds spent per kind of step, so the host overhead can be told from tank time."""

    seconds: dict[str, float] = field(default_factory=dict)

    def add(self, name: str, dt: float) -> None:
        self.seconds[name] = self.seconds.get(name, 0.0) + dt


def execute(
    steps: Sequence[Step],
    rig: RunsTrials,
    *,
    wait: Callable[[float], None] = time.sleep,
    should_stop: Callable[[], bool] = lambda: False,
    abort_check: Callable[[], None] | None = None,
    times: StepTimes | None = None,
) -> Recording | None:
    """Interpret ``steps`` on ``rig``; returns the recording of the RunWaveform step, if any.

    ``wait`` performs Settle and Rest (``time.sleep`` on hardware; the runner passes a no-op on
    the simulated rig, whose time is virtual). A Rest is cut short by ``should_stop``; a wave
    is stopped by ``abort_check`` raising (``SerialRig.run`` polls it mid-wave).
    """
    recording: Recording | None = None
    for step in steps:
        if abort_check is not None:
            abort_check()  # no step starts once an abort was asked for
        t0 = time.perf_counter()
        if isinstance(step, Tare):
            rig.tare(trial_index=step.trial_index)
        elif isinstance(step, Settle):
            wait(step.seconds)
        elif isinstance(step, RunWaveform):
            recording = rig.run(
                step.waveform, trial_index=step.trial_index, abort_check=abort_check
            )
        elif isinstance(step, Park):
            rig.park()
        elif isinstance(step, Rest):
            _interruptible_wait(step.seconds, wait, should_stop)
        else:  # pragma: no cover - the Step union is closed
            raise TypeError(f"unknown plan step {step!r}")
        if times is not None:
            times.add(type(step).__name__, time.perf_counter() - t0)
    return recording


def _interruptible_wait(
    seconds: float, wait: Callable[[float], None], should_stop: Callable[[], bool]
) -> None:
    remaining = seconds
    while remaining > 0 and not should_stop():
        chunk = min(remaining, 0.25)
        wait(chunk)
        remaining -= chunk
