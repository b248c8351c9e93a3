"""The campaign runner: propose -> plan -> rig -> estimate -> score -> store, until a budget.

One loop, one writer. Every decision the runner takes is made from what the database holds,
never from what this process happens to remember, so a campaign killed at any point (kill -9,
power loss) and resumed proposes and measures exactly what the uninterrupted one would have:

- Trials are *slots* ``index = 0, 1, 2, ...``; each slot has one or more *attempts*. The
  index, not a counter of this process, is what the rig receives as the trial's tag, so on the
  simulated rig trial k's physics are a function of (port seed, k) whatever happened before.
- On start-up every attempt left ``running`` is settled (``interrupted``) first; an interrupted
  slot is re-run with the same setting and the same proposal details.
- The optimiser sees the completed and abandoned slots in index order (a pure function of the
  campaign seed and that history), warm-started from the hyperparameters *stored* with the
  previous proposal, which is also what the uninterrupted run used.

Failures (rig errors, invalid recordings, an estimator refusal or an out-of-distribution
input) are stored as ``failed`` and never reach the model; a failed setting is retried
``failure_budget.retries`` times, then avoided like an abandoned one. A setting the rig's
safety limits refuse is ``abandoned`` and never proposed again. The failure budget
(consecutive and total failed attempts) stops a campaign that keeps failing with
:class:`~orchestrator.errors.RunFailed`.

Stops: the trial budget (``max_trials`` slots), ``max_hours`` of trial wall time (all runs of
the campaign together), ``stop_at`` (a trial that would end after it is not started), an
exhausted grid, a first Ctrl-C/SIGTERM (after the current trial), a second Ctrl-C (at once:
the servo is parked and the attempt marked ``interrupted``). The servo is parked on every
exit path.
"""

from __future__ import annotations

import datetime as dt
import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from orchestrator import __version__
from orchestrator.config import (
    CampaignConfig,
    compare_configs,
    config_from_stored,
    config_hash,
    load_campaign,
)
from orchestrator.display import CampaignDisplay, Progress
from orchestrator.errors import RunFailed, UserInputError
from orchestrator.interrupts import InterruptGuard, TrialAborted
from orchestrator.plan import StepTimes, TrialPlan, execute, plan_trial
from orchestrator.store.store import CampaignRecord, Store, StoreError, TrialRecord
from orchestrator.twi_definition import pin_stored_twi, twi_hint

log = logging.getLogger("tentacle.campaign")

# Score attribute names by objective metric (estimators.types.Scores), with the store's spellings.
_METRIC_FIELDS: dict[str, tuple[str, ...]] = {
    "twi": ("twi",),
    "tip_deflection": ("tip_deflection_rad", "tip_deflection"),
    "thrust": ("thrust_mean_n", "thrust_mean"),
}
_TRIAL_COLUMNS: dict[str, str] = {
    "twi": "twi",
    "tip_deflection": "tip_deflection_rad",
    "thrust": "thrust_mean_n",
}
FAULT_FIELDS = ("frames_dropped", "crc_errors", "resyncs", "stalls", "reconnects")


# ---------------------------------------------------------------------------- results


@dataclass(frozen=True)
class TrialTiming:
    """Wall seconds of one attempt by phase; ``host_s`` is everything but the tank's time."""

    index: int
    attempt: int
    propose_s: float
    rig_s: float  # tare, settle, run, park: the trial's own physical time on hardware
    estimate_s: float
    score_s: float
    store_s: float
    total_s: float

    @property
    def host_s(self) -> float:
        return self.total_s - self.rig_s


@dataclass
class RunOutcome:
    """How a run ended; ``exit_code`` is what the CLI exits with."""

    campaign: str
    stop_reason: str
    exit_code: int = 0
    counts: dict[str, int] = field(default_factory=dict)
    trials_run: int = 0
    timings: list[TrialTiming] = field(default_factory=list)
    log_path: Path | None = None
    database: str = ""


# ---------------------------------------------------------------------------- slots


@dataclass(frozen=True)
class _SlotState:
    """What the stored attempts say about the campaign, slot by slot."""

    observations: list[Any]  # orchestrator.optimiser.Observation, index order
    finished_slots: int  # slots that ended completed, abandoned or failed past its retries
    next_index: int
    retry: TrialRecord | None  # the slot to re-run (interrupted, or failed within retries)
    warm_start: dict[str, Any] | None
    consecutive_failures: int
    total_failures: int
    counts: dict[str, int]
    best: TrialRecord | None
    wall_seconds: float


def _objective_value(config: CampaignConfig, trial: TrialRecord) -> float | None:
    value = getattr(trial, _TRIAL_COLUMNS[config.objective.metric])
    return None if value is None else float(value)


def slot_state(config: CampaignConfig, trials: Sequence[TrialRecord]) -> _SlotState:
    """Reduce the stored attempts (ordered by index, attempt) to what the loop needs next."""
    from orchestrator.optimiser import Observation

    by_index: dict[int, list[TrialRecord]] = {}
    for t in trials:
        by_index.setdefault(t.index, []).append(t)
    observations: list[Any] = []
    finished = 0
    retry: TrialRecord | None = None
    warm: dict[str, Any] | None = None
    counts: dict[str, int] = {}
    best: TrialRecord | None = None
    sign = 1.0 if config.objective.direction == "maximize" else -1.0
    retries_allowed = config.failure_budget.retries
    for index in sorted(by_index):
        attempts = by_index[index]
        for a in attempts:
            counts[a.status] = counts.get(a.status, 0) + 1
        last = attempts[-1]
        if last.proposal and last.proposal.get("hyperparameters") is not None:
            warm = last.proposal["hyperparameters"]
        if last.status == "completed":
            value = _objective_value(config, last)
            if value is None or not math.isfinite(value):
                raise RunFailed(f"trial {index} is stored completed without an objective value")
            observations.append(
                Observation(
                    last.frequency_hz,
                    last.amplitude_deg,
                    value,
                    "completed",
                    last.duration_seconds if last.duration_seconds else None,
                )
            )
            finished += 1
            if best is None or sign * value > sign * (_objective_value(config, best) or 0.0):
                best = last
        elif last.status == "abandoned":
            observations.append(
                Observation(last.frequency_hz, last.amplitude_deg, None, "abandoned")
            )
            finished += 1
        elif last.status == "failed":
            failed = sum(1 for a in attempts if a.status == "failed")
            if failed > retries_allowed:
                # Given up: avoided from now on, like an abandoned setting (the row stays failed).
                observations.append(
                    Observation(last.frequency_hz, last.amplitude_deg, None, "abandoned")
                )
                finished += 1
            elif retry is None:
                retry = last
        elif last.status == "interrupted":
            if retry is None:
                retry = last
        else:  # running or proposed: settle_running() runs first, so this is a bug
            raise RunFailed(f"trial {index} attempt {last.attempt} is still {last.status!r}")
    # Failure budget: failed attempts in a row (in the order they ran) and in all.
    ordered = sorted(trials, key=lambda t: (t.started_at or dt.datetime.min, t.id))
    consecutive = 0
    for t in ordered:
        if t.status == "failed":
            consecutive += 1
        elif t.status in ("completed", "abandoned"):
            consecutive = 0
    return _SlotState(
        observations=observations,
        finished_slots=finished,
        next_index=(max(by_index) + 1) if by_index else 0,
        retry=retry,
        warm_start=warm,
        consecutive_failures=consecutive,
        total_failures=counts.get("failed", 0),
        counts=counts,
        best=best,
        wall_seconds=sum(t.wall_seconds or 0.0 for t in trials),
    )


# ---------------------------------------------------------------------------- components


def build_proposer(config: CampaignConfig) -> Any:
    """The optimiser for this campaign (imports torch/BoTorch)."""
    from orchestrator.optimiser import Proposer, SearchSpace, Setting

    ss = config.search_space
    big = 1e6  # an open side of an abandoned region spans everything
    abandoned = []
    for region in ss.abandoned:
        f_lo = config.frequency_to_hz(region.frequency.min) if region.frequency.min else 0.0
        f_hi = config.frequency_to_hz(region.frequency.max) if region.frequency.max else big
        a_lo = region.amplitude_deg.min if region.amplitude_deg.min is not None else 0.0
        a_hi = region.amplitude_deg.max if region.amplitude_deg.max is not None else big
        abandoned.append({"frequency_hz": [f_lo, f_hi], "amplitude_deg": [a_lo, a_hi]})
    space = SearchSpace.from_config(
        ss.frequency.model_dump(exclude_none=True),
        ss.amplitude_deg.model_dump(exclude_none=True),
        f0_hz=config.f0_hz,
        max_speed_deg_s=config.rig.limits.max_speed_deg_s,
        abandoned=abandoned,
    )
    opt = config.optimiser
    grid = None
    if opt.acquisition == "grid":
        grid = [Setting(config.frequency_to_hz(f), a) for f, a in opt.grid_points()]
    return Proposer(
        space,
        acquisition=opt.acquisition,
        exploration_ratio=opt.exploration_ratio,
        initial_design=opt.initial_design,
        seed=opt.seed,
        maximize=config.objective.direction == "maximize",
        grid=grid,
        ucb_beta=opt.ucb_beta,
    )


def open_rig(config: CampaignConfig) -> Any:
    """The rig driver from the campaign's rig section (a real or a ``sim://`` port).

    The constructor opens the port and does the handshake (identify, version, rate).
    """
    from drivers.limits import SafetyLimits
    from drivers.rig import RigSettings, SerialRig

    lim = config.rig.limits
    limits = SafetyLimits.from_degrees(
        max_amplitude_deg=lim.max_amplitude_deg,
        max_frequency_hz=lim.max_frequency_hz,
        max_speed_deg_s=lim.max_speed_deg_s,
        min_offset_deg=lim.min_offset_deg,
        max_offset_deg=lim.max_offset_deg,
    )
    t = config.rig.timeouts
    settings = RigSettings(
        sample_rate_hz=round(config.rig.sample_rate_hz),
        baudrate=config.rig.baud,
        stall_timeout_s=t.read_s,
        stall_abort_s=max(4 * t.read_s, 2.0),
        reconnect_max_backoff_s=max(t.reconnect_backoff_s, 0.05),
        reconnect_budget_s=max(t.reconnect_attempts * t.reconnect_backoff_s, 0.1),
    )
    return SerialRig(
        config.rig.port,
        calibration=config.rig.calibration.to_rig_calibration(),
        limits=limits,
        settings=settings,
        length_m=config.length_m,
    )


def load_estimator(config: CampaignConfig) -> Any:
    from estimators.estimator import FrozenEstimator

    try:
        return FrozenEstimator.load(config.estimator_checkpoint_path())
    except (ValueError, OSError) as exc:
        raise UserInputError(f"estimator.checkpoint: {exc}") from None


def check_trial_length(config: CampaignConfig, estimator: Any, where: str) -> None:
    """Refuse a protocol whose shortest trial is too short for the estimator (nothing run).

    The shortest trial is at the highest frequency: (warm-up + measured cycles) / f_max.
    """
    p = config.protocol
    f_max = config.frequency_bounds_hz[1]
    shortest_s = (p.warmup_cycles + p.measured_cycles) / f_max
    needed_s = estimator.min_steps / estimator.sample_rate_hz
    if shortest_s < needed_s:
        line = _line_of(config, ("protocol", "measured_cycles"))
        raise UserInputError(
            f"{where}{line}: protocol.measured_cycles: {p.warmup_cycles} + {p.measured_cycles} "
            "cycles "
            f"at the highest frequency, {f_max:.4g} Hz, last {shortest_s:.3g} s, but the "
            f"estimator needs recordings of at least {needed_s:.3g} s: add cycles or lower "
            "search_space.frequency.max"
        )


def _line_of(config: CampaignConfig, path: tuple[str, ...]) -> str:
    """``:LINE`` of a field in the campaign's file, or "" when there is no file to point at."""
    from orchestrator.config import _marks_of

    if config.source is None or not config.source.is_file():
        return ""
    line = _marks_of(config.source.read_text(encoding="utf-8")).line_for(path)
    return f":{line}" if line else ""


def plan_for(
    config: CampaignConfig, index: int, frequency_hz: float, amplitude_deg: float
) -> TrialPlan:
    """The trial plan of one setting under the campaign's protocol (the one place it is made)."""
    p = config.protocol
    return plan_trial(
        index,
        frequency_hz,
        math.radians(amplitude_deg),
        offset_rad=math.radians(p.offset_deg),
        warmup_cycles=p.warmup_cycles,
        measured_cycles=p.measured_cycles,
        tare=p.tare,
        settle_s=p.settle_s,
        rest_s=p.rest_s,
    )


class TrialRefused(Exception):
    """The estimator or the metrics refused a recording they cannot judge (a failed trial).

    Only ValueErrors raised by those two calls become this; a ValueError anywhere else in
    the loop is a fault of the program and stops the run rather than burning the budget.
    """


def _refusing(what: str, fn: Any, *args: Any) -> Any:
    try:
        return fn(*args)
    except ValueError as exc:
        raise TrialRefused(f"{what}: {exc}") from exc


def score(config: CampaignConfig, recording: Any, shape: Any) -> Any:
    from estimators.metrics import score_trial

    w = recording.waveform
    return score_trial(
        shape,
        recording.t_s,
        recording.thrust_n,
        w.frequency_hz,
        w.warmup_cycles,
        w.measured_cycles,
        frame=config.twi.frame,
        field=config.twi.field,
    )


def objective_of(config: CampaignConfig, scores: Any) -> float | None:
    for name in _METRIC_FIELDS[config.objective.metric]:
        if hasattr(scores, name):
            value = getattr(scores, name)
            return None if value is None else float(value)
    raise RunFailed(f"scores have no field for objective {config.objective.metric!r}")


# ---------------------------------------------------------------------------- logging


def log_path_for(db_url: str, campaign: str) -> Path:
    """The log file beside the database (``results.db`` -> ``results.log``)."""
    from sqlalchemy.engine import make_url

    url = make_url(db_url)
    db = url.database if url.get_backend_name() == "sqlite" else None
    if db and db != ":memory:" and not db.startswith("file:"):
        return Path(db).with_suffix(".log")
    return Path(f"tentacle-{campaign}.log")


def _attach_log(path: Path) -> logging.Handler:
    handler = logging.FileHandler(path, encoding="utf-8")
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
    log.addHandler(handler)
    log.setLevel(logging.INFO)
    log.propagate = False
    return handler


# ---------------------------------------------------------------------------- opening


def open_campaign(
    store: Store,
    config: CampaignConfig,
    yaml_text: str,
    *,
    resume: bool,
    extend: bool,
    where: str,
) -> CampaignRecord:
    """Create the campaign, or check that resuming it with this file is allowed."""
    record = store.get_campaign(config.name)
    shown = store.url.render_as_string(hide_password=True)
    if record is None:
        if resume:
            raise UserInputError(
                f"{where}: no campaign named {config.name!r} in {shown} to resume "
                "(run it without --resume to start it)"
            )
        return store.create_campaign(config.name, yaml_text, config_hash(config), __version__)
    if not resume:
        raise UserInputError(
            f"{where}: a campaign named {config.name!r} already exists in {shown}; add "
            "--resume to continue it, or give the new campaign another name"
        )
    old = config_from_stored(record.yaml_text, f"{config.name} (stored)")
    old = pin_stored_twi(store, record, old)
    diff = compare_configs(old, config)
    if diff.refused:
        raise UserInputError(f"{where}: {diff.explain()}{twi_hint(diff, old)}")
    if diff.allowed:
        if not extend:
            raise UserInputError(
                f"{where}: the campaign file changed since {config.name!r} started "
                f"({', '.join(diff.allowed)}); add --extend to continue under the new values"
            )
        store.update_campaign_config(
            record.id, yaml_text, config_hash(config), __version__, "extended"
        )
        log.info("campaign %s extended: %s", config.name, ", ".join(diff.allowed))
    return record


# ---------------------------------------------------------------------------- the loop


class CampaignRunner:
    """Runs one campaign to a stop. Build with :func:`run_campaign` unless testing parts."""

    def __init__(
        self,
        config: CampaignConfig,
        store: Store,
        campaign: CampaignRecord,
        *,
        guard: InterruptGuard,
        display: CampaignDisplay,
        estimator: Any = None,
        clock: Callable[[], dt.datetime] = dt.datetime.now,
    ) -> None:
        self.config = config
        self.store = store
        self.campaign = campaign
        self.guard = guard
        self.display = display
        self.clock = clock
        self.timings: list[TrialTiming] = []
        self.rig: Any = None
        self.estimator: Any = estimator
        self.proposer: Any = None
        self.started = clock()
        self.stop_at = config.budget.stop_at_datetime(self.started)
        metric = config.objective.metric
        self.progress = Progress(
            campaign=config.name,
            objective={"tip_deflection": "tip_deg", "thrust": "thrust_N"}.get(metric, metric),
            total_trials=config.budget.max_trials,
        )
        self._faults: dict[str, int] = dict.fromkeys(FAULT_FIELDS, 0)
        # Device time is virtual on the simulator: waiting would only waste the host's time.
        self._wait: Callable[[float], None] = (
            (lambda _s: None) if config.rig.simulated else time.sleep
        )

    # -- events ---------------------------------------------------------------------
    def _event(self, message: str, level: int = logging.INFO) -> None:
        log.log(level, "%s: %s", self.config.name, message)
        self.display.event(message, self.progress)

    def _refresh(self, state: _SlotState) -> None:
        p = self.progress
        p.finished = state.finished_slots
        p.completed = state.counts.get("completed", 0)
        p.consecutive_failures = state.consecutive_failures
        p.total_failures = state.total_failures
        if state.best is not None:
            p.best_index = state.best.index
            value = _objective_value(self.config, state.best)
            if value is not None and self.config.objective.metric == "tip_deflection":
                value = math.degrees(value)  # the user's unit, as the display's label says
            p.best_value = value
            p.best_setting = _setting_text(state.best.frequency_hz, state.best.amplitude_deg)
        p.faults = dict(self._faults)

    # -- the loop -------------------------------------------------------------------
    def run(self) -> RunOutcome:
        name = self.config.name
        settled = self.store.settle_running(self.campaign.id)
        if settled:
            self._event(f"settled {len(settled)} trial(s) left running: marked interrupted")
        self.store.set_campaign_status(self.campaign.id, "running")
        outcome = RunOutcome(campaign=name, stop_reason="")
        status, reason = "stopped", ""
        try:
            self.proposer = build_proposer(self.config)
            if self.estimator is None:
                self.estimator = load_estimator(self.config)
            self._event(f"estimator {self.estimator.content_hash[:12]} loaded")
            status, reason = self._loop(outcome)
        except TrialAborted:
            status, reason = "interrupted", "aborted by a second Ctrl-C"
            outcome.exit_code = self.guard.exit_code or 130
        except RunFailed as exc:
            status, reason = "failed", str(exc)
            raise
        except BaseException as exc:
            status, reason = "failed", f"{type(exc).__name__}: {exc}"
            raise
        finally:
            self._shutdown_rig()
            outcome.stop_reason = reason
            try:
                with self.guard.critical():
                    self.store.set_campaign_status(self.campaign.id, status, reason)
            except TrialAborted:
                pass  # already shutting down: the status was written (the block was not cut)
            state = slot_state(self.config, self.store.trials(self.campaign.id))
            outcome.counts = state.counts
            outcome.timings = self.timings
            self._refresh(state)
            self.progress.current_index = None
            self._event(f"campaign {status}: {reason}")
        return outcome

    def _loop(self, outcome: RunOutcome) -> tuple[str, str]:
        from orchestrator.optimiser import Proposal, SearchExhausted

        cfg = self.config
        while True:
            # The loop's own bookkeeping (reading the history back) is host overhead too.
            t_start = time.perf_counter()
            state = slot_state(cfg, self.store.trials(self.campaign.id))
            self._refresh(state)
            fb = cfg.failure_budget
            if state.consecutive_failures >= fb.max_consecutive:
                raise RunFailed(
                    f"{state.consecutive_failures} trials failed in a row "
                    f"(failure_budget.max_consecutive = {fb.max_consecutive}); last reason: "
                    f"{self._last_failure_reason()}"
                )
            if state.total_failures >= fb.max_total:
                raise RunFailed(
                    f"{state.total_failures} trials failed in all (failure_budget.max_total = "
                    f"{fb.max_total}); last reason: {self._last_failure_reason()}"
                )
            if self.guard.stop_requested:
                outcome.exit_code = self.guard.exit_code
                return "stopped", f"stopped by {self.guard.signal_name} after the current trial"
            budget = cfg.budget
            if budget.max_trials is not None and state.finished_slots >= budget.max_trials:
                return "completed", f"budget reached: {budget.max_trials} trials"
            if budget.max_hours is not None and (state.wall_seconds >= budget.max_hours * 3600.0):
                return "completed", f"budget reached: {budget.max_hours:g} hours of trials"

            if state.retry is not None:
                index = state.retry.index
                proposal = Proposal.from_dict(state.retry.proposal or {})
                propose_s = 0.0
                why = f"re-running trial {index} ({state.retry.status}: {state.retry.reason})"
                self._event(why)
            else:
                index = state.next_index
                try:
                    t0 = time.perf_counter()
                    proposal = self.proposer.propose(state.observations, state.warm_start)
                    propose_s = time.perf_counter() - t0
                except SearchExhausted as exc:
                    return "completed", f"search exhausted: {exc}"
            setting = proposal.setting
            plan = self._plan(index, setting.frequency_hz, setting.amplitude_deg)
            if self.stop_at is not None:
                ends = self.clock() + dt.timedelta(seconds=plan.physical_seconds)
                if ends > self.stop_at:
                    return (
                        "completed",
                        f"stop_at {self.stop_at:%Y-%m-%d %H:%M}: no time for a trial",
                    )
            if self.guard.stop_requested:
                outcome.exit_code = self.guard.exit_code
                return "stopped", f"stopped by {self.guard.signal_name} before trial {index}"
            self._run_trial(index, proposal, plan, propose_s, t_start)
            outcome.trials_run += 1

    def _plan(self, index: int, frequency_hz: float, amplitude_deg: float) -> TrialPlan:
        return plan_for(self.config, index, frequency_hz, amplitude_deg)

    def _run_trial(
        self, index: int, proposal: Any, plan: TrialPlan, propose_s: float, t_start: float
    ) -> None:
        cfg = self.config
        s = proposal.setting
        text = _setting_text(s.frequency_hz, s.amplitude_deg, cfg.f0_hz)
        self.progress.current_index = index
        self.progress.current_setting = text
        trial_id: int | None = None
        try:
            with self.guard.critical():
                trial_id = self.store.begin_trial(
                    self.campaign.id,
                    index,
                    s.frequency_hz,
                    s.amplitude_deg,
                    s.frequency_hz / cfg.f0_hz,
                    proposal.to_dict(),
                    offset_deg=cfg.protocol.offset_deg,
                )
            self._acquire_and_store(trial_id, index, proposal, plan, propose_s, t_start, text)
        except TrialAborted:
            parked = self._park_now()
            if trial_id is not None:
                self._close_aborted(trial_id)
            where = "servo parked" if parked else "before the rig was connected: servo not moved"
            self._event(f"trial {index} interrupted ({where})", logging.WARNING)
            raise
        if not self.guard.stop_requested and plan.recover:
            execute(plan.recover, self.rig, wait=self._wait, should_stop=self._stopping)

    def _close_aborted(self, trial_id: int) -> None:
        record = self.store.trial(trial_id)
        if record is not None and record.status in ("running", "proposed"):
            with self.guard.critical():
                self.store.mark_trial(trial_id, "interrupted", "aborted by a second Ctrl-C")

    def _acquire_and_store(
        self,
        trial_id: int,
        index: int,
        proposal: Any,
        plan: TrialPlan,
        propose_s: float,
        t_start: float,
        text: str,
    ) -> None:
        cfg = self.config
        attempt = self._attempt_of(trial_id)
        self._event(f"trial {index} (attempt {attempt}) started: {text} [{proposal.phase}]")
        times = StepTimes()
        recording = shape = scores = None
        estimate_s = score_s = 0.0
        status, reason, objective = "completed", None, None
        try:
            self._ensure_rig()
            recording = execute(
                plan.acquire,
                self.rig,
                wait=self._wait,
                should_stop=lambda: self.guard.abort_requested,
                abort_check=self.guard.check_abort,
                times=times,
            )
            if recording is None:
                raise RunFailed(f"trial {index}: the plan recorded nothing")
            self._count_faults(recording.quality)
            if not recording.quality.valid:
                status = "failed"
                reason = "invalid recording: " + "; ".join(recording.quality.reasons)
            else:
                t0 = time.perf_counter()
                shape = _refusing("estimator", self.estimator.estimate, recording)
                estimate_s = time.perf_counter() - t0
                if getattr(shape, "out_of_distribution", False):
                    status, reason = "failed", "estimator: pressures out of its training range"
                else:
                    t0 = time.perf_counter()
                    scores = _refusing("metrics", score, cfg, recording, shape)
                    objective = objective_of(cfg, scores)
                    score_s = time.perf_counter() - t0
                    if objective is None or not math.isfinite(objective):
                        status, reason = "failed", f"objective {cfg.objective.metric} not finite"
        except Exception as exc:
            try:
                status, reason = self._classify(exc)
            except Exception:
                # Not a trial failure but a fault of this program: close the row, then raise.
                with self.guard.critical():
                    self.store.finish_trial(
                        trial_id, "failed", reason=f"internal error: {type(exc).__name__}: {exc}"
                    )
                raise
            if status == "rig-lost":
                status = "failed"
                self._drop_rig()
        rig_s = sum(times.seconds.get(k, 0.0) for k in ("Tare", "Settle", "RunWaveform", "Park"))
        t0 = time.perf_counter()
        with self.guard.critical():
            self.store.finish_trial(
                trial_id,
                status,
                reason=reason,
                recording=recording,
                shape=shape,
                scores=scores,
                objective=objective,
                estimator_hash=self.estimator.content_hash if shape is not None else None,
                duration_seconds=plan.physical_seconds,
                wall_seconds=time.perf_counter() - t_start,
            )
        store_s = time.perf_counter() - t0
        self.timings.append(
            TrialTiming(
                index=index,
                attempt=attempt,
                propose_s=propose_s,
                rig_s=rig_s,
                estimate_s=estimate_s,
                score_s=score_s,
                store_s=store_s,
                total_s=time.perf_counter() - t_start,
            )
        )
        p = self.progress
        p.finished_this_run += 1
        p.last_status = status
        p.last_scores = {} if scores is None else _score_summary(scores)
        done = f": {reason}" if reason else f": {_objective_text(cfg.objective.metric, objective)}"
        self._event(f"trial {index} {status}{done}")

    # -- helpers --------------------------------------------------------------------
    def _stopping(self) -> bool:
        return self.guard.stop_requested

    def _attempt_of(self, trial_id: int) -> int:
        record = self.store.trial(trial_id)
        return 1 if record is None else record.attempt

    def _last_failure_reason(self) -> str:
        failed = [t for t in self.store.trials(self.campaign.id) if t.status == "failed"]
        if not failed:
            return "-"
        last = max(failed, key=lambda t: (t.finished_at or dt.datetime.min, t.id))
        return last.reason or "-"

    def _classify(self, exc: Exception) -> tuple[str, str]:
        """Map an exception during a trial to (status, reason)."""
        from drivers.errors import PortLostError, RigError, SafetyLimitError

        if isinstance(exc, SafetyLimitError):
            return "abandoned", f"refused by the rig's safety limits: {exc}"
        if isinstance(exc, PortLostError):
            return "rig-lost", f"rig: {type(exc).__name__}: {exc}"
        if isinstance(exc, RigError):
            return "failed", f"rig: {type(exc).__name__}: {exc}"
        if isinstance(exc, TrialRefused):
            return "failed", f"refused: {exc}"
        raise exc

    def _count_faults(self, quality: Any) -> None:
        for name in FAULT_FIELDS:
            self._faults[name] += int(getattr(quality, name, 0) or 0)

    def _ensure_rig(self) -> None:
        if self.rig is None:
            self.progress.rig_status = f"connecting to {self.config.rig.port}"
            rig = open_rig(self.config)
            ident = rig.identity
            self.rig = rig
            firmware = getattr(ident, "firmware", "") or "connected"
            self.progress.rig_status = f"{self.config.rig.port}: {firmware}"
            self._event(f"rig connected: {self.progress.rig_status}")

    def _drop_rig(self) -> None:
        """Close a rig whose port went away; the next attempt reconnects."""
        rig, self.rig = self.rig, None
        self.progress.rig_status = "port lost: reconnecting on the next trial"
        if rig is not None:
            try:
                rig.close()
            except Exception as exc:  # the port is gone already; say so and go on
                log.warning("closing the lost rig failed: %s", exc)

    def _park_now(self) -> bool:
        """Park the servo and log where the device says it is (the evidence it parked)."""
        if self.rig is None:
            return False
        try:
            self.rig.park()
            status = self.rig.status()
            centre = self.rig.calibration.servo.center_counts
            log.info(
                "%s: servo parked: device reports %d counts (neutral %d), state %s",
                self.config.name,
                status.servo_counts,
                centre,
                status.state.name,
            )
        except Exception as exc:
            log.error("%s: parking the servo failed: %s", self.config.name, exc)
            return False
        return True

    def _shutdown_rig(self) -> None:
        """Park and close on every exit path (the device's watchdog parks it as well)."""
        if self.rig is None:
            return
        self._park_now()
        try:
            self.rig.close()
        except Exception as exc:
            log.error("closing the rig failed: %s", exc)
        self.rig = None
        self.progress.rig_status = "parked and closed"


def _setting_text(frequency_hz: float, amplitude_deg: float, f0_hz: float | None = None) -> str:
    ratio = f" (f/f0 {frequency_hz / f0_hz:.3f})" if f0_hz else ""
    return f"{frequency_hz:.3f} Hz{ratio}, {amplitude_deg:.2f} deg"


def _objective_text(metric: str, value: float | None) -> str:
    """The objective as the user reads it: degrees for the tip, newtons for thrust."""
    if value is None:
        return f"{metric}=-"
    if metric == "tip_deflection":
        return f"tip_deflection={math.degrees(value):.4g} deg"
    if metric == "thrust":
        return f"thrust={value:.4g} N"
    return f"{metric}={value:.4g}"


def _score_summary(scores: Any) -> dict[str, float]:
    """The last scores for the display, in the user's units (degrees at the edge)."""
    out = {}
    for label, names in _METRIC_FIELDS.items():
        for n in names:
            v = getattr(scores, n, None)
            if isinstance(v, int | float) and math.isfinite(v):
                if label == "tip_deflection":
                    out["tip_deg"] = math.degrees(float(v))
                else:
                    out["thrust_N" if label == "thrust" else label] = float(v)
                break
    return out


# ---------------------------------------------------------------------------- entry points


def run_campaign(
    config: CampaignConfig,
    yaml_text: str,
    *,
    resume: bool = False,
    extend: bool = False,
    db_url: str | None = None,
    display: CampaignDisplay | None = None,
    where: str | None = None,
) -> RunOutcome:
    """Run (or resume) a validated campaign. Raises UserInputError / RunFailed."""
    url = db_url or config.database
    where = where or (str(config.source) if config.source else config.name)
    # Everything that can refuse the campaign is checked before the database is touched.
    estimator = load_estimator(config)
    check_trial_length(config, estimator, where)
    try:
        store = Store.open(url)
    except StoreError as exc:
        raise UserInputError(str(exc)) from None
    handler: logging.Handler | None = None
    try:
        record = open_campaign(store, config, yaml_text, resume=resume, extend=extend, where=where)
        path = log_path_for(url, config.name)
        handler = _attach_log(path)
        log.info(
            "%s: %s (config %s, software %s, database %s)",
            config.name,
            "resumed" if resume else "started",
            config_hash(config)[:12],
            __version__,
            url,
        )
        display = display or CampaignDisplay()
        with InterruptGuard() as guard, display:
            runner = CampaignRunner(
                config, store, record, guard=guard, display=display, estimator=estimator
            )
            outcome = runner.run()
        outcome.log_path = path
        outcome.database = url
        return outcome
    finally:
        if handler is not None:
            log.removeHandler(handler)
            handler.close()
        store.close()


def run_file(
    path: str | Path,
    *,
    resume: bool = False,
    extend: bool = False,
    db_url: str | None = None,
    display: CampaignDisplay | None = None,
) -> RunOutcome:
    """``tentacle run FILE``: validate the file completely first (nothing touched if bad)."""
    config = load_campaign(path)
    text = Path(path).read_text(encoding="utf-8")
    return run_campaign(config, text, resume=resume, extend=extend, db_url=db_url, display=display)


def resume_named(
    name: str,
    *,
    db_url: str = "sqlite:///results.db",
    extend: bool = False,
    display: CampaignDisplay | None = None,
) -> RunOutcome:
    """``tentacle resume NAME``: continue from the campaign file stored in the database.

    The stored YAML is the campaign's own record of what it is; ``--extend`` is accepted for
    symmetry with ``run --resume`` but has nothing to extend with (give the edited file to
    ``tentacle run FILE --resume --extend`` instead).
    """
    try:
        store = Store.open(db_url, create=False)
    except StoreError as exc:
        raise UserInputError(str(exc)) from None
    try:
        record = store.get_campaign(name)
        if record is None:
            known = ", ".join(c.name for c in store.list_campaigns()) or "none"
            raise UserInputError(
                f"no campaign named {name!r} in {db_url} (campaigns there: {known})"
            )
    finally:
        store.close()
    config = config_from_stored(record.yaml_text, f"{name} (stored in {db_url})")
    return run_campaign(
        config,
        record.yaml_text,
        resume=True,
        extend=extend,
        db_url=db_url,
        display=display,
        where=f"{name} (stored in {db_url})",
    )
