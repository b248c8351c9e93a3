"""One trial measured: plan -> rig -> recording -> estimator -> scores, as a frozen result.

After Optuna's ``_run_trial`` with ``study/_tell.py``: :func:`measure_trial` runs the
trial's acquisition steps and judges what came back, and :func:`settle` is the one place
that decides the attempt's :class:`~orchestrator.trial_state.TrialStatus`. Nothing here
writes to the store or touches the display: the loop (``campaign_loop.py``) does that
with the :class:`TrialResult`.

Which exception ends a trial how is the table :data:`TRIAL_EXCEPTIONS`, read top to
bottom; an exception it does not name is a fault of this program and is raised.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from drivers.errors import (
    EmergencyStopError,
    PortLostError,
    RigError,
    SafetyLimitError,
    StallError,
)
from orchestrator.campaign.plan import StepTimes, TrialPlan, execute
from orchestrator.campaign.robot_scores import with_swim_speed
from orchestrator.errors import RunFailed
from orchestrator.metric_registry import metric
from orchestrator.trial_state import TrialStatus

if TYPE_CHECKING:
    from drivers.recording import Recording
    from estimators.types import Scores, ShapeSeries
    from orchestrator.config import CampaignConfig, TwiConfig
    from orchestrator.protocols import Estimator, RunsTrials

# The plan steps whose time is the trial's own physical time on the hardware.
RIG_STEPS = ("Tare", "Settle", "RunWaveform", "Park")


class TrialRefused(Exception):
    """The estimator or the metrics refused a recording they cannot judge (a failed trial).

    Only ValueErrors raised by those two calls become this; a ValueError anywhere else in
    the loop is a fault of the program and stops the run rather than burning the budget.
    """


def refusing(what: str, fn: Callable[..., Any], *args: Any) -> Any:
    """``fn(*args)``, its ValueError turned into :class:`TrialRefused` naming ``what``."""
    try:
        return fn(*args)
    except ValueError as exc:
        raise TrialRefused(f"{what}: {exc}") from exc


def _lost_stall(exc: BaseException) -> bool:
    # A rig that answers nothing at all (no sample of the wave) is lost; a stall after data
    # arrived is the trial's failure.
    return isinstance(exc, StallError) and exc.samples_received == 0


@dataclass(frozen=True)
class ExceptionRule:
    """One row of the exception -> status table.

    ``reason`` is formatted with ``name`` (the exception's class name) and ``exc``;
    ``rig_lost`` marks the link's fault rather than the setting's; ``when`` narrows the
    row to some instances of ``exc_type``.
    """

    exc_type: type[BaseException]
    status: TrialStatus
    reason: str
    rig_lost: bool = False
    when: Callable[[BaseException], bool] | None = None
    held: bool = False  # the rig is held by its operator (the e-stop): wait for the release


TRIAL_EXCEPTIONS: tuple[ExceptionRule, ...] = (
    ExceptionRule(
        SafetyLimitError, TrialStatus.ABANDONED, "refused by the rig's safety limits: {exc}"
    ),
    ExceptionRule(PortLostError, TrialStatus.INTERRUPTED, "rig lost: {name}: {exc}", True),
    # Somebody pressed the emergency stop: not the setting's fault; the run waits for it.
    ExceptionRule(
        EmergencyStopError, TrialStatus.INTERRUPTED, "emergency stop: {exc}", True, held=True
    ),
    ExceptionRule(
        StallError, TrialStatus.INTERRUPTED, "rig lost: {name}: {exc}", True, _lost_stall
    ),
    ExceptionRule(RigError, TrialStatus.FAILED, "rig: {name}: {exc}"),
    ExceptionRule(TrialRefused, TrialStatus.FAILED, "refused: {exc}"),
)


@dataclass(frozen=True)
class Verdict:
    """An attempt's final status and reason; ``rig_lost``: the rig, not the setting, failed
    (stored ``interrupted``: no retry, no failure budget spent, the slot re-run first)."""

    status: TrialStatus
    reason: str | None
    rig_lost: bool = False
    came_back: bool = False  # lost mid-trial, but the port came back (nothing to reconnect)
    held: bool = False  # the emergency stop: wait for its release before the next trial


def classify(exc: BaseException) -> Verdict:
    """The verdict of an exception raised during a trial, from :data:`TRIAL_EXCEPTIONS`.

    Raises:
        exc itself: when no row names it (a fault of this program, not of the trial).
    """
    for rule in TRIAL_EXCEPTIONS:
        if isinstance(exc, rule.exc_type) and (rule.when is None or rule.when(exc)):
            reason = rule.reason.format(name=type(exc).__name__, exc=exc)
            return Verdict(rule.status, reason, rig_lost=rule.rig_lost, held=rule.held)
    raise exc


def settle(verdict: Verdict, recording: Recording | None) -> Verdict:
    """The one place an attempt's final state is decided (``study/_tell.py``'s job).

    A failed attempt whose recording saw the port vanish and come back is the link's
    fault, not the setting's: it becomes ``interrupted`` and rig-lost.
    """
    if (
        verdict.status is TrialStatus.FAILED
        and recording is not None
        and recording.quality.reconnects
    ):
        reason = (verdict.reason or "").replace("invalid recording", "rig lost", 1)
        return Verdict(TrialStatus.INTERRUPTED, reason, rig_lost=True, came_back=True)
    return verdict


@dataclass(frozen=True)
class TrialResult:
    """What one attempt measured, and its settled status."""

    verdict: Verdict
    recording: Recording | None = None
    shape: ShapeSeries | None = None
    scores: Scores | None = None
    objective: float | None = None
    estimate_s: float = 0.0
    score_s: float = 0.0
    rig_s: float = 0.0

    @property
    def status(self) -> TrialStatus:
        return self.verdict.status

    @property
    def reason(self) -> str | None:
        return self.verdict.reason


def score(recording: Recording, shape: ShapeSeries, twi: TwiConfig) -> Scores:
    """The trial's scores under a TWI definition (the campaign's ``config.twi``)."""
    from estimators.metrics import score_trial

    w = recording.waveform
    return score_trial(
        shape,
        recording.t_s,
        recording.thrust_n,
        w.frequency_hz,
        w.warmup_cycles,
        w.measured_cycles,
        frame=twi.frame,
        field=twi.field,
    )


def objective_of(config: CampaignConfig, scores: Any) -> float | None:
    """The campaign's objective from the scores (SI, the registry's score attribute)."""
    m = metric(config.objective.metric)
    if not hasattr(scores, m.score_attribute):
        raise RunFailed(f"scores have no field for objective {config.objective.metric!r}")
    value = getattr(scores, m.score_attribute)
    return None if value is None else float(value)


@dataclass
class _Partial:
    """What the attempt has produced so far (kept when an exception ends it)."""

    recording: Recording | None = None
    shape: ShapeSeries | None = None
    scores: Scores | None = None
    objective: float | None = None
    estimate_s: float = 0.0
    score_s: float = 0.0


def _judge(config: CampaignConfig, estimator: Estimator, got: _Partial) -> Verdict:
    """Quality, estimate, score, objective: the first that fails decides the verdict."""
    recording = got.recording
    assert recording is not None
    if not recording.quality.valid:
        reason = "invalid recording: " + "; ".join(recording.quality.reasons)
        return Verdict(TrialStatus.FAILED, reason)
    t0 = time.perf_counter()
    got.shape = shape = refusing("estimator", estimator.estimate, recording)
    got.estimate_s = time.perf_counter() - t0
    if getattr(shape, "out_of_distribution", False):
        return Verdict(TrialStatus.FAILED, "estimator: pressures out of its training range")
    t0 = time.perf_counter()
    got.scores = refusing("metrics", score, recording, shape, config.twi)
    got.scores = refusing("swim_speed", with_swim_speed, config, recording, got.scores)
    got.objective = objective = objective_of(config, got.scores)
    got.score_s = time.perf_counter() - t0
    if objective is None or not math.isfinite(objective):
        return Verdict(TrialStatus.FAILED, f"objective {config.objective.metric} not finite")
    return Verdict(TrialStatus.COMPLETED, None)


def measure_trial(
    config: CampaignConfig,
    plan: TrialPlan,
    rig: RunsTrials,
    estimator: Estimator,
    *,
    wait: Callable[[float], None],
    should_stop: Callable[[], bool],
    abort_check: Callable[[], None],
    on_recording: Callable[[Recording], None] = lambda _r: None,
) -> TrialResult:
    """Run the plan's acquisition on the rig, estimate, score: the attempt's result.

    ``on_recording`` sees the recording as soon as it exists (the loop counts its faults).
    Raises what :func:`classify` does not know (a fault of this program), and
    ``TrialAborted`` from ``abort_check`` (a second Ctrl-C).
    """
    times = StepTimes()
    got = _Partial()
    try:
        got.recording = execute(
            plan.acquire,
            rig,
            wait=wait,
            should_stop=should_stop,
            abort_check=abort_check,
            times=times,
        )
        if got.recording is None:
            raise RunFailed(f"trial {plan.trial_index}: the plan recorded nothing")
        on_recording(got.recording)
        verdict = _judge(config, estimator, got)
    except Exception as exc:
        verdict = classify(exc)
    return TrialResult(
        verdict=settle(verdict, got.recording),
        recording=got.recording,
        shape=got.shape,
        scores=got.scores,
        objective=got.objective,
        estimate_s=got.estimate_s,
        score_s=got.score_s,
        rig_s=sum(times.seconds.get(k, 0.0) for k in RIG_STEPS),
    )
