"""The campaign loop: slots, budgets and store writes, one trial after another, to a stop.

One loop, one writer. Each turn reads the stored attempts back (``slots.slot_state``),
checks the failure budget and the stops, takes the next setting (a slot to re-run, or the
proposer's), measures it (``trial_measure.measure_trial``) and writes the settled result.
The rig's life (connect, reconnect after a loss, park) is ``rig_session.RigSession``'s; the
parts are built by ``setup``; the entry points are in ``runner``.
"""

from __future__ import annotations

import datetime as dt
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from orchestrator import alerts
from orchestrator.campaign.approval_gate import ApprovalGate, Closed
from orchestrator.campaign.interrupts import InterruptGuard, TrialAborted
from orchestrator.campaign.plan import TrialPlan, execute
from orchestrator.campaign.rig_session import RigSession
from orchestrator.campaign.setup import build_proposer, load_estimator
from orchestrator.campaign.slots import SlotState
from orchestrator.campaign.trial_measure import TrialResult, classify, measure_trial, settle
from orchestrator.campaign.trial_sources import Chosen, SingleRig, Stop, TrialSource, Wait
from orchestrator.config import CampaignConfig
from orchestrator.console.display import (
    CampaignDisplay,
    Progress,
    objective_text,
    score_summary,
    setting_text,
)
from orchestrator.errors import RunFailed
from orchestrator.faults import LINK_FAULTS
from orchestrator.metric_registry import metric
from orchestrator.protocols import Estimator, Proposer
from orchestrator.store.errors import DatabaseUnavailable
from orchestrator.store.store import CampaignRecord, Store, StoreError
from orchestrator.trial_state import CampaignStatus, TrialStatus

if TYPE_CHECKING:
    from drivers.recording import Recording
    from orchestrator.protocols import Rig

log = logging.getLogger("tentacle.campaign")
POLL_S = 0.2  # how often a source with nothing to start is asked again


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
    # How to go on after a non-zero exit; empty: `tentacle resume NAME --db DATABASE`.
    restart_hint: str = ""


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
        estimator: Estimator | None = None,
        clock: Callable[[], dt.datetime] = dt.datetime.now,
        source: TrialSource | None = None,
    ) -> None:
        self.config = config
        self.store = store
        self.campaign = campaign
        self.guard = guard
        self.display = display
        self.clock = clock
        self.source: TrialSource = source if source is not None else SingleRig()
        approve = config.optimiser
        self.gate = (
            ApprovalGate(approve.approve_timeout_s, POLL_S, worker=self.source.worker)
            if approve.approve
            else None
        )
        self.timings: list[TrialTiming] = []
        self.estimator: Estimator | None = estimator
        self.proposer: Proposer | None = None
        self.started = clock()
        self.stop_at = config.budget.stop_at_datetime(self.started)
        self.progress = Progress(
            campaign=config.name,
            objective=metric(config.objective.metric).name,
            total_trials=config.budget.max_trials,
        )
        self._faults: dict[str, int] = dict.fromkeys(LINK_FAULTS, 0)
        self.rigs = RigSession(config, self.progress, self.event, self._resume_hint)
        # Device time is virtual on the simulator: waiting would only waste the host's time
        # (a real-time twin, `realtime=1`, waits as a tank does).
        self._wait: Callable[[float], None] = (
            (lambda _s: None) if config.rig.virtual_time else time.sleep
        )

    @property
    def rig(self) -> Rig | None:
        return self.rigs.rig

    @rig.setter
    def rig(self, rig: Rig | None) -> None:
        self.rigs.attach(rig)

    # -- events ---------------------------------------------------------------------
    def event(self, message: str, level: int = logging.INFO) -> None:
        log.log(level, "%s: %s", self.config.name, message)
        self.display.event(message, self.progress)

    def _resume_hint(self) -> str:
        return self.source.resume_hint(self)

    def refresh(self, state: SlotState) -> None:
        p = self.progress
        p.finished = state.finished_slots
        p.completed = state.counts.get(TrialStatus.COMPLETED, 0)
        p.consecutive_failures = state.consecutive_failures
        p.total_failures = state.total_failures
        if state.best is not None:
            p.best_index = state.best.index
            p.best_value = metric(self.config.objective.metric).to_display(state.best.objective)
            p.best_setting = setting_text(state.best.frequency_hz, state.best.amplitude_deg)
        p.faults = dict(self._faults)

    # -- the run --------------------------------------------------------------------
    def run(self) -> RunOutcome:
        name = self.config.name
        self.source.open(self)
        self.store.set_campaign_status(self.campaign.id, CampaignStatus.RUNNING)
        outcome = RunOutcome(campaign=name, stop_reason="")
        status, reason = CampaignStatus.STOPPED, ""
        locked_out = False  # stopped while the database was locked: its writes will fail too
        stall = (
            alerts.start_stall_watch(self.config.alerts, name, lambda: len(self.timings))
            if self.source.announces
            else None
        )
        try:
            self.proposer = build_proposer(self.config)
            if self.estimator is None:
                self.estimator = load_estimator(self.config)
            self.source.ready(self)
            status, reason = self._loop(outcome)
        except TrialAborted:
            status, reason = CampaignStatus.INTERRUPTED, "aborted by a second Ctrl-C"
            outcome.exit_code = self.guard.exit_code or 130
        except (StoreError, DatabaseUnavailable) as exc:
            if not self.guard.stop_requested:
                status, reason = CampaignStatus.FAILED, str(exc)
                raise
            status, reason = self._stopped_by_database(exc, outcome)
            locked_out = True
        except RunFailed as exc:
            status, reason = CampaignStatus.FAILED, str(exc)
            raise
        except BaseException as exc:
            status, reason = CampaignStatus.FAILED, f"{type(exc).__name__}: {exc}"
            raise
        finally:
            self.guard.closing()  # a Ctrl-C from here on must not cut the clean-up short
            try:
                failing = status is CampaignStatus.FAILED or locked_out
                self._wrap_up(outcome, status, reason, failing=failing)
            finally:
                if stall is not None:
                    stall.stop()
                if self.source.announces:
                    alerts.notify_end(self.config.alerts, name, status, reason)
        return outcome

    def _stopped_by_database(
        self, exc: Exception, outcome: RunOutcome
    ) -> tuple[CampaignStatus, str]:
        """A stop asked for while another process held the database: the write gave up at
        once (store/lock_wait.py, store/outage.py), so the run is stopped, not failed; the
        attempt it could not store is left running and settled by the next start."""
        reason = f"stopped by {self.guard.signal_name} while the database was locked"
        log.error("%s: %s (%s)", self.config.name, reason, exc)
        outcome.exit_code = self.guard.exit_code
        return CampaignStatus.STOPPED, reason

    def _wrap_up(
        self, outcome: RunOutcome, status: CampaignStatus, reason: str, *, failing: bool
    ) -> None:
        """Park, record how the run ended, count. While an error is on its way out, a second
        one here (the disk that failed the trial fails this write too) must not hide it."""
        self.rigs.shutdown()
        outcome.stop_reason = reason
        outcome.timings = self.timings
        outcome.restart_hint = self.source.restart_hint(self)
        try:
            state = self.source.record_end(self, status, reason)
            outcome.counts = state.counts
            self.refresh(state)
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
            self.event(self.source.end_line(status, reason))

    # -- the loop -------------------------------------------------------------------
    def _loop(self, outcome: RunOutcome) -> tuple[CampaignStatus, str]:
        waiting = ""
        while True:
            # The loop's own bookkeeping (reading the history back) is host overhead too.
            t_start = time.perf_counter()
            if self.rigs.loss.pending is not None:
                self.rigs.recover(self.guard.stop_requested)
            got = self.source.next(self)
            if isinstance(got, Stop):
                if got.exit_code is not None:
                    outcome.exit_code = got.exit_code
                return got.status, got.reason
            if isinstance(got, Wait):
                if got.reason != waiting:
                    self.event(f"waiting: {got.reason}")
                    waiting = got.reason
                time.sleep(POLL_S)
                continue
            waiting = ""
            closed = self._run_trial(got, t_start)
            if closed is None:
                outcome.trials_run += 1
            elif closed.stop is not None:
                outcome.exit_code = closed.stop.exit_code or 0
                return closed.stop.status, closed.stop.reason

    # -- one trial ------------------------------------------------------------------
    def _run_trial(self, chosen: Chosen, t_start: float) -> Closed | None:
        """Begin, measure and close one trial; how the approval gate closed it, if it did."""
        cfg = self.config
        plan = chosen.plan
        s = chosen.proposal.setting
        text = setting_text(s.frequency_hz, s.amplitude_deg, cfg.f0_hz)
        self.progress.current_index = chosen.index
        self.progress.current_setting = text
        self.progress.start_trial(plan.physical_seconds)
        trial_id: int | None = None
        try:
            with self.guard.critical():
                trial_id = self.source.begin(self, chosen)
            if self.gate is not None:
                closed = self.gate.wait(self, chosen, trial_id)
                if closed is not None:
                    self.progress.end_trial()
                    return closed
            self._acquire_and_store(trial_id, chosen, t_start, text)
        except self.source.lost as exc:  # a worker's lease: nothing of the trial is written
            self.progress.end_trial()
            self.event(f"trial {chosen.index}: {exc}", logging.WARNING)
        except TrialAborted:
            self.progress.end_trial()
            servo = self.rigs.servo_after_abort(self.rigs.park_now())
            if trial_id is not None:
                self._close_aborted(trial_id)
            self.event(f"trial {chosen.index} interrupted ({servo})", logging.WARNING)
            raise
        finally:
            self.source.done()
        if not self.guard.stop_requested and plan.recover and self.rig is not None:
            execute(plan.recover, self.rig, wait=self._wait, should_stop=self._stopping)
        return None

    def _close_aborted(self, trial_id: int) -> None:
        record = self.store.trial(trial_id)
        if record is not None and not TrialStatus(record.status).is_final():
            with self.guard.critical():
                self.store.mark_trial(
                    trial_id, TrialStatus.INTERRUPTED, "aborted by a second Ctrl-C"
                )

    def _measure(self, trial_id: int, plan: TrialPlan) -> TrialResult:
        """The attempt measured; a fault of this program closes its row, then is raised."""
        assert self.estimator is not None
        try:
            try:
                rig = self.rigs.ensure()
            except Exception as exc:  # a rig that cannot be (re)opened fails the trial
                return TrialResult(settle(classify(exc), None))
            return measure_trial(
                self.config,
                plan,
                rig,
                self.estimator,
                wait=self._wait,
                should_stop=lambda: self.guard.abort_requested,
                abort_check=self.guard.check_abort,
                on_recording=self._count_faults,
            )
        except Exception as exc:
            with self.guard.critical():
                self.store.finish_trial(
                    trial_id,
                    TrialStatus.FAILED,
                    reason=f"internal error: {type(exc).__name__}: {exc}",
                )
            raise

    def _acquire_and_store(self, trial_id: int, chosen: Chosen, t_start: float, text: str) -> None:
        plan = chosen.plan
        attempt = self._attempt_of(trial_id)
        phase = chosen.proposal.phase
        self.event(f"trial {chosen.index} (attempt {attempt}) started: {text} [{phase}]")
        result = self._measure(trial_id, plan)
        self.rigs.loss.note(result.verdict)
        assert self.estimator is not None
        t0 = time.perf_counter()
        with self.guard.critical():
            self.store.finish_trial(
                trial_id,
                result.status,
                reason=result.reason,
                recording=result.recording,
                shape=result.shape,
                scores=result.scores,
                objective=result.objective,
                estimator_hash=self.estimator.content_hash if result.shape is not None else None,
                duration_seconds=plan.physical_seconds,
                wall_seconds=time.perf_counter() - t_start,
            )
        store_s = time.perf_counter() - t0
        self.timings.append(
            TrialTiming(
                index=chosen.index,
                attempt=attempt,
                propose_s=chosen.propose_s,
                rig_s=result.rig_s,
                estimate_s=result.estimate_s,
                score_s=result.score_s,
                store_s=store_s,
                total_s=time.perf_counter() - t_start,
            )
        )
        self._show_result(chosen.index, result)

    def _show_result(self, index: int, result: TrialResult) -> None:
        p = self.progress
        p.finished_this_run += 1
        p.end_trial()
        p.last_status = result.status
        p.last_scores = {} if result.scores is None else score_summary(result.scores)
        reason = result.reason
        shown = objective_text(self.config.objective.metric, result.objective)
        self.event(f"trial {index} {result.status}: {reason if reason else shown}")

    # -- helpers --------------------------------------------------------------------
    def _stopping(self) -> bool:
        return self.guard.stop_requested

    def _attempt_of(self, trial_id: int) -> int:
        record = self.store.trial(trial_id)
        return 1 if record is None else record.attempt

    def _count_faults(self, recording: Recording) -> None:
        quality = recording.quality
        for name in LINK_FAULTS:
            self._faults[name] += int(getattr(quality, name, 0) or 0)
