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
safety limits refuse is ``abandoned`` and never proposed again. A rig lost mid-trial is not
the setting's fault: the attempt is kept ``interrupted`` (no retry, no failure budget spent)
and re-run; the run reconnects once, or stops resumably (docs/campaigns.md). The failure budget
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

from orchestrator import __version__, alerts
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
from orchestrator.store.leases import DEFAULT_GRACE_S, Heartbeat, LeaseHeld, new_owner
from orchestrator.store.store import CampaignExists, CampaignRecord, Store, StoreError, TrialRecord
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


def build_search_space(config: CampaignConfig) -> Any:
    """The optimiser's search space (no torch); ValueError when nothing in it is feasible."""
    from orchestrator.optimiser import SearchSpace

    ss = config.search_space
    big = 1e6  # an open side of an abandoned region spans everything
    abandoned = []
    for region in ss.abandoned:
        f_lo = config.frequency_to_hz(region.frequency.min) if region.frequency.min else 0.0
        f_hi = config.frequency_to_hz(region.frequency.max) if region.frequency.max else big
        a_lo = region.amplitude_deg.min if region.amplitude_deg.min is not None else 0.0
        a_hi = region.amplitude_deg.max if region.amplitude_deg.max is not None else big
        abandoned.append({"frequency_hz": [f_lo, f_hi], "amplitude_deg": [a_lo, a_hi]})
    return SearchSpace.from_config(
        ss.frequency.model_dump(exclude_none=True),
        ss.amplitude_deg.model_dump(exclude_none=True),
        f0_hz=config.f0_hz,
        max_speed_deg_s=config.rig.limits.max_speed_deg_s,
        abandoned=abandoned,
    )


def check_search_space(config: CampaignConfig, where: str) -> None:
    """Refuse a space the optimiser could not search (all of it abandoned): nothing run."""
    try:
        build_search_space(config)
    except ValueError as exc:
        path = ("search_space", "abandoned") if config.search_space.abandoned else ("search_space",)
        line = _line_of(config, path)
        raise UserInputError(f"{where}{line}: {'.'.join(path)}: {exc}") from None


def build_proposer(config: CampaignConfig) -> Any:
    """The optimiser for this campaign (imports torch/BoTorch)."""
    from orchestrator.optimiser import Proposer, Setting

    space = build_search_space(config)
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
        max_dropped_fraction=config.rig.recording.max_dropped_fraction,
        max_gap_s=config.rig.recording.max_gap_s,
    )
    return SerialRig(
        config.rig.port,
        calibration=config.rig.calibration.to_rig_calibration(),
        limits=limits,
        settings=settings,
        length_m=config.length_m,
    )


def connect_rig(config: CampaignConfig, where: str) -> Any:
    """Open the rig before anything is stored: a rig that cannot be opened is bad input.

    A wrong port, a device that does not answer, or another firmware would fail every
    trial; refusing the campaign here (exit 2) stores nothing, so fixing the port and
    running again starts it cleanly.
    """
    from drivers.errors import RigError

    try:
        return open_rig(config)
    except RigError as exc:
        line = _line_of(config, ("rig", "port"))
        raise UserInputError(
            f"{where}{line}: rig.port: cannot open the rig at {config.rig.port!r}: {exc} "
            "(check the cable and the port name; `tentacle check FILE --rig` tests it)"
        ) from None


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


@dataclass
class RigLoss:
    """The rig lost during this run: the trial's reason, and losses in a row (this run only).

    Not kept in the database on purpose: a resume starts after the rig was fixed, so
    earlier losses say nothing about the rig it talks to now.
    """

    pending: str | None = None  # a loss not yet recovered from
    came_back: bool = False  # the port came back within the trial (nothing to reconnect)
    in_a_row: int = 0

    def judge(self, status: str, reason: str | None, recording: Any) -> tuple[str, str | None]:
        """The attempt's stored (status, reason): a lost rig makes it ``interrupted``.

        Interrupted, the setting spends no retry and no failure budget, and the slot is
        re-run first with the same setting and proposal (on resume too).
        """
        if status == "failed" and recording is not None and recording.quality.reconnects:
            # The port vanished mid-trial and came back: the link's fault, not the setting's.
            status, self.came_back = "rig-lost", True
            reason = (reason or "").replace("invalid recording", "rig lost", 1)
        if status != "rig-lost":
            self.in_a_row = 0
            return status, reason
        self.pending = reason
        return "interrupted", reason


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
    lease_owner: str | None = None,
    lease_grace_s: float = DEFAULT_GRACE_S,
    estimator_hash: str | None = None,
    allow_estimator_change: bool = False,
) -> CampaignRecord:
    """Create the campaign, or check that resuming it with this file is allowed.

    With ``lease_owner`` the campaign's lease is claimed first (with the creation, or before
    anything of a resume is written): a campaign another live process runs is refused.
    With ``estimator_hash`` a resume must score with the estimator the campaign began with.
    """
    record = store.get_campaign(config.name)
    shown = store.url.render_as_string(hide_password=True)
    exists = (
        f"{where}: a campaign named {config.name!r} already exists in {shown}; add "
        "--resume to continue it, or give the new campaign another name"
    )
    if record is None:
        if resume:
            raise UserInputError(
                f"{where}: no campaign named {config.name!r} in {shown} to resume "
                "(run it without --resume to start it)"
            )
        source = config.source.resolve().parent if config.source is not None else None
        try:
            return store.create_campaign(
                config.name,
                yaml_text,
                config_hash(config),
                __version__,
                source_dir=None if source is None else str(source),
                estimator_hash=estimator_hash,
                lease_owner=lease_owner,
                lease_grace_s=lease_grace_s,
            )
        except CampaignExists:  # another process created it between our look and our write
            raise UserInputError(exists + " (another process created it just now)") from None
    if not resume:
        raise UserInputError(exists)
    if lease_owner is not None:
        try:
            store.claim_lease(record.id, lease_owner, lease_grace_s)
        except LeaseHeld as exc:
            raise UserInputError(
                f"{where}: campaign {config.name!r} in {shown} is running in another "
                f"process: {exc}. Wait for it to end, or stop it (Ctrl-C) first"
            ) from None
    old = config_from_stored(record.yaml_text, f"{config.name} (stored)")
    old = pin_stored_twi(store, record, old)
    diff = compare_configs(old, config)
    if diff.refused:
        raise UserInputError(f"{where}: {diff.explain()}{twi_hint(diff, old)}")
    if diff.allowed and not extend:
        raise UserInputError(
            f"{where}: the campaign file changed since {config.name!r} started "
            f"({', '.join(diff.allowed)}); add --extend to continue under the new values"
        )
    if estimator_hash is not None:  # before the extension is written: refused, nothing is
        check_estimator(store, record, config, estimator_hash, allow_estimator_change, where)
    if diff.allowed:
        store.update_campaign_config(
            record.id, yaml_text, config_hash(config), __version__, "extended"
        )
        log.info("campaign %s extended: %s", config.name, ", ".join(diff.allowed))
    return record


def campaign_estimator_hash(store: Store, record: CampaignRecord) -> str | None:
    """The estimator a campaign scores with: as recorded, else (a campaign from before the
    record was kept) the one its last scored trial used; None if nothing was scored."""
    _source, recorded = store.provenance(record.id)
    if recorded is not None:
        return recorded
    scored = [t for t in store.trials(record.id) if t.estimator_hash]
    return scored[-1].estimator_hash if scored else None


def check_estimator(
    store: Store,
    record: CampaignRecord,
    config: CampaignConfig,
    estimator_hash: str,
    allow_change: bool,
    where: str,
) -> None:
    """Refuse to resume with an estimator other than the campaign's, unless allowed; an
    allowed change is recorded in the campaign's config history."""
    old = campaign_estimator_hash(store, record)
    if old == estimator_hash:
        return
    if old is None:
        store.record_estimator(record.id, estimator_hash)
        return
    if not allow_change:
        raise UserInputError(
            f"{where}: estimator.checkpoint {config.estimator_checkpoint_path()} has content "
            f"hash {estimator_hash}, but campaign {config.name!r} was scored with {old}: its "
            "trials would be scored by two estimators. Put the original checkpoint back, or "
            "add --allow-estimator-change to continue with this one (the change is recorded)"
        )
    store.record_estimator(
        record.id,
        estimator_hash,
        reason=f"estimator changed: {old} -> {estimator_hash} (--allow-estimator-change)",
    )
    log.warning(
        "campaign %s: estimator changed from %s to %s (--allow-estimator-change)",
        config.name,
        old,
        estimator_hash,
    )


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
        self._rig_was_connected = False  # since this process started (the servo may move)
        self._park_error = ""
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
        self._rig_loss = RigLoss()
        self._rig_announced = False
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
        stall = alerts.start_stall_watch(self.config.alerts, name, lambda: len(self.timings))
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
            self.guard.closing()  # a Ctrl-C from here on must not cut the clean-up short
            try:
                self._wrap_up(outcome, status, reason, failing=status == "failed")
            finally:
                if stall is not None:
                    stall.stop()
                alerts.notify_end(self.config.alerts, name, status, reason)
        return outcome

    def _wrap_up(self, outcome: RunOutcome, status: str, reason: str, *, failing: bool) -> None:
        """Park, record how the run ended, count. While an error is on its way out, a second
        one here (the disk that failed the trial fails this write too) must not hide it."""
        self._shutdown_rig()
        outcome.stop_reason = reason
        outcome.timings = self.timings
        try:
            try:
                with self.guard.critical():
                    self.store.set_campaign_status(self.campaign.id, status, reason)
            except TrialAborted:
                pass  # already shutting down: the status was written (the block was not cut)
            state = slot_state(self.config, self.store.trials(self.campaign.id))
            outcome.counts = state.counts
            self._refresh(state)
        except Exception as exc:
            if not failing:
                raise
            log.error(
                "%s: could not record the end of the run (%s: %s)",
                self.config.name,
                type(exc).__name__,
                exc,
            )
        finally:
            self.progress.current_index = None
            self._event(f"campaign {status}: {reason}")

    def _loop(self, outcome: RunOutcome) -> tuple[str, str]:
        from orchestrator.optimiser import Proposal, SearchExhausted

        cfg = self.config
        while True:
            # The loop's own bookkeeping (reading the history back) is host overhead too.
            t_start = time.perf_counter()
            if self._rig_loss.pending is not None:
                self._recover_rig()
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
        self.progress.start_trial(plan.physical_seconds)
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
            self.progress.end_trial()
            servo = self._servo_after_abort(self._park_now())
            if trial_id is not None:
                self._close_aborted(trial_id)
            self._event(f"trial {index} interrupted ({servo})", logging.WARNING)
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
        status, reason = self._rig_loss.judge(status, reason, recording)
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
        p.end_trial()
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
        from drivers.errors import PortLostError, RigError, SafetyLimitError, StallError

        if isinstance(exc, SafetyLimitError):
            return "abandoned", f"refused by the rig's safety limits: {exc}"
        if isinstance(exc, PortLostError) or (
            isinstance(exc, StallError) and exc.samples_received == 0
        ):
            return "rig-lost", f"rig lost: {type(exc).__name__}: {exc}"
        if isinstance(exc, RigError):
            return "failed", f"rig: {type(exc).__name__}: {exc}"
        if isinstance(exc, TrialRefused):
            return "failed", f"refused: {exc}"
        raise exc

    def _count_faults(self, quality: Any) -> None:
        for name in FAULT_FIELDS:
            self._faults[name] += int(getattr(quality, name, 0) or 0)

    def _ensure_rig(self) -> None:
        """Open the rig if nobody did (run_campaign opens it before the database)."""
        if self.rig is None:
            self.progress.rig_status = f"connecting to {self.config.rig.port}"
            self.rig = open_rig(self.config)
            self._rig_announced = False
        if not self._rig_announced:
            self._rig_announced = True
            self._rig_was_connected = True
            firmware = getattr(self.rig.identity, "firmware", "") or "connected"
            self.progress.rig_status = f"{self.config.rig.port}: {firmware}"
            self._event(f"rig connected: {self.progress.rig_status}")

    def _recover_rig(self) -> None:
        """After a trial lost the rig: reconnect once, or stop the run (it stays resumable).

        Bounded: one reconnect (the driver's ``reconnect_budget_s``) per loss, and
        ``failure_budget.max_consecutive`` losses in a row in this run stop it.
        """
        from drivers.errors import RigError

        if self.guard.stop_requested:
            return  # the user asked to stop: no reconnect wait first (the slot stays to re-run)
        loss = self._rig_loss
        reason, loss.pending = loss.pending, None
        came_back, loss.came_back = loss.came_back, False
        loss.in_a_row += 1
        name, limit = self.config.name, self.config.failure_budget.max_consecutive
        db = self.store.url.render_as_string(hide_password=True)
        again = f"reconnect the rig, then: tentacle resume {name} --db {db} (its trial is re-run)"
        if loss.in_a_row >= limit:
            raise RunFailed(
                f"the rig was lost in {loss.in_a_row} trials in a row (failure_budget."
                f"max_consecutive = {limit}); last: {reason}; {again}"
            )
        if came_back:
            return
        self.progress.rig_status = "rig lost: reconnecting"
        try:
            if self.rig is None:
                self.rig = open_rig(self.config)
            else:
                self.rig.reconnect()
        except RigError as exc:
            self.progress.rig_status = "rig lost"
            raise RunFailed(f"{reason}; it did not come back ({exc}); {again}") from None
        self.progress.rig_status = f"{self.config.rig.port}: reconnected"
        self._event(f"rig reconnected after: {reason}", logging.WARNING)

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
            self._park_error = f"{type(exc).__name__}: {exc}"
            return False
        return True

    def _servo_after_abort(self, parked: bool) -> str:
        """What is true about the servo after an abort, for the person who pressed Ctrl-C."""
        watchdog = "the device's watchdog parks it 1 s after the host falls silent"
        if parked:
            return "servo parked"
        if self.rig is not None:  # connected, but PARK went unanswered (the port is failing)
            return f"parking the servo failed ({self._park_error}): {watchdog}"
        if self._rig_was_connected:  # dropped after its port was lost, mid-campaign
            return f"the rig's port is lost, so the servo could not be parked from here: {watchdog}"
        return "the rig was not connected yet: servo not moved"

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
    allow_estimator_change: bool = False,
    lease_grace_s: float = DEFAULT_GRACE_S,
) -> RunOutcome:
    """Run (or resume) a validated campaign. Raises UserInputError / RunFailed.

    The campaign's lease is held from its opening to the end (renewed by a heartbeat
    thread), so a second process on the same campaign is refused (see store/leases.py).
    """
    url = db_url or config.database
    where = where or (str(config.source) if config.source else config.name)
    # Everything that can refuse the campaign is checked before the database is touched.
    estimator = load_estimator(config)
    check_trial_length(config, estimator, where)
    check_search_space(config, where)
    rig = connect_rig(config, where)
    try:
        store = Store.open(url, create=not resume)  # a resume never creates a database
    except StoreError as exc:
        rig.close()
        raise UserInputError(f"{where}: {exc}") from None
    handler: logging.Handler | None = None
    heartbeat: Heartbeat | None = None
    try:
        record = open_campaign(
            store,
            config,
            yaml_text,
            resume=resume,
            extend=extend,
            where=where,
            lease_owner=new_owner(),
            lease_grace_s=lease_grace_s,
            estimator_hash=estimator.content_hash,
            allow_estimator_change=allow_estimator_change,
        )
        if store.lease is not None:
            heartbeat = Heartbeat(store, store.lease).start()
        path = log_path_for(url, config.name)
        handler = _attach_log(path)
        if store.lease is not None and store.lease.taken_over:
            log.warning("%s: took over the stale lease of %s", config.name, store.lease.taken_over)
        log.info(
            "%s: %s (config %s, software %s, database %s)",
            config.name,
            "resumed" if resume else "started",
            config_hash(config)[:12],
            __version__,
            url,
        )
        from orchestrator.space_coverage import describe

        log.info(
            "%s: %s",
            config.name,
            describe(config.speed_limit_removes(), config.rig.limits.max_speed_deg_s),
        )
        display = display or CampaignDisplay()
        notice = getattr(display, "stop_requested", None)  # says on screen what Ctrl-C does
        with InterruptGuard(on_first=notice) as guard, display:
            runner = CampaignRunner(
                config, store, record, guard=guard, display=display, estimator=estimator
            )
            runner.rig = rig
            outcome = runner.run()
        outcome.log_path = path
        outcome.database = url
        return outcome
    finally:
        rig.close()  # idempotent: the runner parked and closed it on its own way out
        _let_go(store, heartbeat)
        if handler is not None:
            log.removeHandler(handler)
            handler.close()
        store.close()


def _let_go(store: Store, heartbeat: Heartbeat | None) -> None:
    """Stop renewing and release the lease; a failure here (the disk is full) only means
    the lease expires by itself after its grace period."""
    if heartbeat is not None:
        heartbeat.stop()
    lease = store.lease
    if lease is None:
        return
    try:
        store.release_lease(lease)
    except Exception as exc:
        log.warning("releasing the campaign's lease failed (it expires by itself): %s", exc)


def run_file(
    path: str | Path,
    *,
    resume: bool = False,
    extend: bool = False,
    db_url: str | None = None,
    display: CampaignDisplay | None = None,
    allow_estimator_change: bool = False,
    lease_grace_s: float = DEFAULT_GRACE_S,
) -> RunOutcome:
    """``tentacle run FILE``: validate the file completely first (nothing touched if bad)."""
    config = load_campaign(path)
    text = Path(path).read_text(encoding="utf-8")
    return run_campaign(
        config,
        text,
        resume=resume,
        extend=extend,
        db_url=db_url,
        display=display,
        allow_estimator_change=allow_estimator_change,
        lease_grace_s=lease_grace_s,
    )


def resume_named(
    name: str,
    *,
    db_url: str = "sqlite:///results.db",
    extend: bool = False,
    display: CampaignDisplay | None = None,
    allow_estimator_change: bool = False,
    lease_grace_s: float = DEFAULT_GRACE_S,
) -> RunOutcome:
    """``tentacle resume NAME``: continue from the campaign file stored in the database.

    The stored YAML is the campaign's own record of what it is; ``--extend`` is accepted for
    symmetry with ``run --resume`` but has nothing to extend with (give the edited file to
    ``tentacle run FILE --resume --extend`` instead). Relative paths in it (the estimator's
    checkpoint) resolve against the folder the campaign file was in when it started; a
    campaign stored before that folder was recorded resolves them from the current folder.
    """
    try:
        store = Store.open(db_url, create=False, readonly=True)
    except StoreError as exc:
        raise UserInputError(str(exc)) from None
    try:
        record = store.get_campaign(name)
        if record is None:
            known = ", ".join(c.name for c in store.list_campaigns()) or "none"
            raise UserInputError(
                f"no campaign named {name!r} in {db_url} (campaigns there: {known})"
            )
        source_dir, _estimator = store.provenance(record.id)
    finally:
        store.close()
    config = config_from_stored(record.yaml_text, f"{name} (stored in {db_url})")
    if source_dir is not None:
        # The file itself may have changed or gone: only its folder is used (for paths).
        config._source = Path(source_dir) / f"{name}.stored.yaml"
    return run_campaign(
        config,
        record.yaml_text,
        resume=True,
        extend=extend,
        db_url=db_url,
        display=display,
        where=f"{name} (stored in {db_url})",
        allow_estimator_change=allow_estimator_change,
        lease_grace_s=lease_grace_s,
    )
