"""Where the campaign loop's next trial comes from: the single rig's proposer or a claim.

The loop (``loop.CampaignRunner``) is one for a single rig and for a worker of a shared
campaign (after Optuna's ``study/_optimize.py``: one ``_run_trial`` for the sequential and
the parallel path). Each turn it asks its :class:`TrialSource` for the next trial and gets:

- :class:`Chosen`: the slot, its proposal and plan, and (a claim) the trial row already
  inserted; the loop begins it (``begin``), measures it and closes it;
- :class:`Wait`: nothing can start now (other rigs run the rest of the budget); the loop
  says why once and asks again after a poll interval;
- :class:`Stop`: the run ends, with the campaign status and the reason.

What differs between the two is the source's: settling what was left running (at start for
a single rig, at every claim for workers), how the run's end is recorded (a worker sets the
campaign's status only if it completed or no other worker is live), the restart hint
(``tentacle resume`` or the rejoin command), the lease a worker may lose mid-trial, and
releasing the claim once its trial is closed.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol

from orchestrator.campaign.setup import plan_for
from orchestrator.campaign.slots import SlotState, slot_state
from orchestrator.errors import RunFailed
from orchestrator.optimiser.types import Proposal, SearchExhausted
from orchestrator.store import researcher
from orchestrator.trial_state import CampaignStatus, TrialStatus

if TYPE_CHECKING:
    import datetime as dt

    from orchestrator.campaign.interrupts import InterruptGuard
    from orchestrator.campaign.plan import TrialPlan
    from orchestrator.campaign.worker_choice import Chooser
    from orchestrator.config import CampaignConfig
    from orchestrator.protocols import Estimator, Proposer
    from orchestrator.store.coordination import Coordinator
    from orchestrator.store.store import CampaignRecord, Store

log = logging.getLogger("tentacle.campaign")


@dataclasses.dataclass(frozen=True)
class Chosen:
    """The trial the loop runs next: its slot, setting, plan and (a claim's) row."""

    index: int
    proposal: Proposal
    propose_s: float
    plan: TrialPlan
    trial_id: int | None = None  # inserted already (a claim); None: the loop begins it
    settled: tuple[int, ...] = ()  # trial ids the source settled as interrupted for it
    details: dict[str, Any] | None = None  # what is stored as its proposal (None: proposal's)


@dataclasses.dataclass(frozen=True)
class Wait:
    """Nothing starts now; the loop asks again after a poll interval."""

    reason: str


@dataclasses.dataclass(frozen=True)
class Stop:
    """The run ends: the campaign's status, why, and the exit status a signal asks for."""

    status: CampaignStatus
    reason: str
    exit_code: int | None = None


Next = Chosen | Wait | Stop


class LoopView(Protocol):
    """What a source reads of the loop that runs it."""

    config: CampaignConfig
    store: Store
    campaign: CampaignRecord
    guard: InterruptGuard
    proposer: Proposer | None
    estimator: Estimator | None
    clock: Callable[[], dt.datetime]
    stop_at: dt.datetime | None

    def event(self, message: str, level: int = logging.INFO) -> None: ...

    def refresh(self, state: SlotState) -> None: ...


class TrialSource(Protocol):
    """The single rig's proposer or a worker's claim (module docstring)."""

    announces: bool  # the run's own alerts: the stall watch and the end notice
    lost: tuple[type[BaseException], ...]  # a trial lost mid-run (its lease): logged, not raised

    @property
    def worker(self) -> str | None:
        """The worker's name (None: a single rig)."""

    def open(self, loop: LoopView) -> None:
        """Before the run's first turn (the campaign is not marked running yet)."""

    def ready(self, loop: LoopView) -> None:
        """The proposer and estimator are built; the first turn comes next."""

    def next(self, loop: LoopView) -> Next: ...

    def begin(self, loop: LoopView, chosen: Chosen) -> int:
        """The trial's row id (inserted here, or by the claim already)."""

    def done(self) -> None:
        """The trial is closed, lost or aborted."""

    def record_end(self, loop: LoopView, status: CampaignStatus, reason: str) -> SlotState:
        """Write how the run ended; the campaign's slots as they are now."""

    def end_line(self, status: CampaignStatus, reason: str) -> str: ...

    def restart_hint(self, loop: LoopView) -> str: ...

    def resume_hint(self, loop: LoopView) -> str: ...


def stop_requested(loop: LoopView, when: str) -> Stop:
    guard = loop.guard
    return Stop(CampaignStatus.STOPPED, f"stopped by {guard.signal_name} {when}", guard.exit_code)


def last_failure_reason(loop: LoopView) -> str:
    import datetime as dt

    failed = [t for t in loop.store.trials(loop.campaign.id) if t.status == TrialStatus.FAILED]
    if not failed:
        return "-"
    last = max(failed, key=lambda t: (t.finished_at or dt.datetime.min, t.id))
    return last.reason or "-"


# ---------------------------------------------------------------------------- one rig


class SingleRig:
    """One process, one rig: re-run a slot or propose, then begin the trial (``tentacle run``)."""

    announces = True
    lost: tuple[type[BaseException], ...] = ()
    worker: str | None = None

    def open(self, loop: LoopView) -> None:
        settled = loop.store.settle_running(loop.campaign.id)
        if settled:
            loop.event(f"settled {len(settled)} trial(s) left running: marked interrupted")

    def ready(self, loop: LoopView) -> None:
        assert loop.estimator is not None
        loop.event(f"estimator {loop.estimator.content_hash[:12]} loaded")

    def next(self, loop: LoopView) -> Next:
        cfg = loop.config
        state = slot_state(cfg, loop.store.trials(loop.campaign.id))
        loop.refresh(state)
        _check_failure_budget(loop, state)
        stop = _stop_before_proposing(loop, state)
        if stop is not None:
            return stop
        try:
            index, details, propose_s = self._setting(loop, state)
        except SearchExhausted as exc:
            return Stop(CampaignStatus.COMPLETED, f"search exhausted: {exc}")
        proposal = Proposal.from_dict(details)
        s = proposal.setting
        plan = plan_for(cfg, index, s.frequency_hz, s.amplitude_deg, **s.wave_fields())
        if loop.stop_at is not None:
            import datetime as dt

            if loop.clock() + dt.timedelta(seconds=plan.physical_seconds) > loop.stop_at:
                why = f"stop_at {loop.stop_at:%Y-%m-%d %H:%M}: no time for a trial"
                return Stop(CampaignStatus.COMPLETED, why)
        if loop.guard.stop_requested:
            return stop_requested(loop, f"before trial {index}")
        return Chosen(index, proposal, propose_s, plan, details=details)

    def _setting(self, loop: LoopView, state: SlotState) -> tuple[int, dict[str, Any], float]:
        """The slot to re-run (same setting, same proposal), else the next enqueued setting,
        else the proposer's next one: the slot and the proposal's details as stored."""
        if state.retry is not None:
            retry = state.retry
            loop.event(f"re-running trial {retry.index} ({retry.status}: {retry.reason})")
            stored = retry.proposal or {}
            if stored.get("phase") == researcher.ENQUEUED:
                return retry.index, dict(stored), 0.0
            return retry.index, Proposal.from_dict(stored).to_dict(), 0.0
        queued = researcher.next_queued(loop.store, loop.campaign.id)
        if queued is not None:
            loop.event(f"running the setting {queued.enqueued_by} enqueued")
            return state.next_index, researcher.queued_proposal(queued), 0.0
        assert loop.proposer is not None
        t0 = time.perf_counter()
        proposal = loop.proposer.propose(state.observations, state.warm_start)
        return state.next_index, proposal.to_dict(), time.perf_counter() - t0

    def begin(self, loop: LoopView, chosen: Chosen) -> int:
        cfg = loop.config
        s = chosen.proposal.setting
        return loop.store.begin_trial(
            loop.campaign.id,
            chosen.index,
            s.frequency_hz,
            s.amplitude_deg,
            s.frequency_hz / cfg.f0_hz,
            chosen.details if chosen.details is not None else chosen.proposal.to_dict(),
            offset_deg=cfg.offset_deg_for(s.amplitude_deg)
            if s.offset_deg is None
            else s.offset_deg,
            status=TrialStatus.PROPOSED if cfg.optimiser.approve else TrialStatus.RUNNING,
        )

    def done(self) -> None:
        pass

    def record_end(self, loop: LoopView, status: CampaignStatus, reason: str) -> SlotState:
        from orchestrator.campaign.interrupts import TrialAborted

        try:
            with loop.guard.critical():
                loop.store.set_campaign_status(loop.campaign.id, status, reason)
        except TrialAborted:
            pass  # already shutting down: the status was written (the block was not cut)
        return slot_state(loop.config, loop.store.trials(loop.campaign.id))

    def end_line(self, status: CampaignStatus, reason: str) -> str:
        return f"campaign {status}: {reason}"

    def restart_hint(self, loop: LoopView) -> str:
        return ""  # the CLI's own: `tentacle resume NAME --db DATABASE`

    def resume_hint(self, loop: LoopView) -> str:
        db = loop.store.url.render_as_string(hide_password=True)
        name = loop.config.name
        return f"reconnect the rig, then: tentacle resume {name} --db {db} (its trial is re-run)"


def _check_failure_budget(loop: LoopView, state: SlotState) -> None:
    fb = loop.config.failure_budget
    if state.consecutive_failures >= fb.max_consecutive:
        raise RunFailed(
            f"{state.consecutive_failures} trials failed in a row "
            f"(failure_budget.max_consecutive = {fb.max_consecutive}); last reason: "
            f"{last_failure_reason(loop)}"
        )
    if state.total_failures >= fb.max_total:
        raise RunFailed(
            f"{state.total_failures} trials failed in all (failure_budget.max_total = "
            f"{fb.max_total}); last reason: {last_failure_reason(loop)}"
        )


def _stop_before_proposing(loop: LoopView, state: SlotState) -> Stop | None:
    """A requested stop or a spent budget, checked before the next setting is chosen."""
    if loop.guard.stop_requested:
        return stop_requested(loop, "after the current trial")
    budget = loop.config.budget
    if budget.max_trials is not None and state.finished_slots >= budget.max_trials:
        return Stop(CampaignStatus.COMPLETED, f"budget reached: {budget.max_trials} trials")
    if budget.max_hours is not None and (state.wall_seconds >= budget.max_hours * 3600.0):
        why = f"budget reached: {budget.max_hours:g} hours of trials"
        return Stop(CampaignStatus.COMPLETED, why)
    return None


# ---------------------------------------------------------------------------- a worker


class Claimed:
    """One worker of a shared campaign: each trial claimed atomically (store/claims.py)."""

    announces = False  # the campaign's alerts are not each worker's
    lost: tuple[type[BaseException], ...]

    def __init__(self, coordinator: Coordinator) -> None:
        from orchestrator.store.leases import LeaseLost

        self.coordinator = coordinator
        self.chooser: Chooser | None = None
        self.lost = (LeaseLost,)

    @property
    def name(self) -> str:
        return self.coordinator.info.name

    @property
    def worker(self) -> str | None:
        return self.name

    def open(self, loop: LoopView) -> None:
        pass  # stale trials are settled by each claim

    def ready(self, loop: LoopView) -> None:
        from orchestrator.campaign.worker_choice import Chooser

        assert loop.proposer is not None
        store, cid = loop.store, loop.campaign.id
        self.chooser = Chooser(
            loop.config, loop.proposer, self.name, queued=lambda: researcher.next_queued(store, cid)
        )
        loop.event(f"worker {self.name} joined; estimator loaded")

    def next(self, loop: LoopView) -> Next:
        from orchestrator.store.claims import NoTrial

        assert self.chooser is not None
        if loop.guard.stop_requested:
            return stop_requested(loop, "after the current trial")
        t0 = time.perf_counter()
        got = self.coordinator.claim(self.chooser)
        if self.chooser.last_state is not None:
            loop.refresh(self.chooser.last_state.slots)
        if isinstance(got, NoTrial):
            return Stop(CampaignStatus.COMPLETED, got.reason) if got.final else Wait(got.reason)
        for trial_id in got.settled:
            loop.event(f"settled trial id {trial_id} of a stale worker: interrupted")
        proposal = Proposal.from_dict(got.proposal)
        s = proposal.setting
        plan = plan_for(loop.config, got.index, s.frequency_hz, s.amplitude_deg, **s.wave_fields())
        return Chosen(
            got.index, proposal, time.perf_counter() - t0, plan, got.trial_id, got.settled
        )

    def begin(self, loop: LoopView, chosen: Chosen) -> int:
        assert chosen.trial_id is not None  # the claim inserted it
        return chosen.trial_id

    def done(self) -> None:
        self.coordinator.finished()

    def record_end(self, loop: LoopView, status: CampaignStatus, reason: str) -> SlotState:
        from orchestrator.campaign.worker_choice import shared_state
        from orchestrator.store import workers

        with loop.store.reading() as s:
            live = workers.live_workers(s, loop.campaign.id)
        others = [w for w in live if w != self.name]
        if status is CampaignStatus.COMPLETED or not others:  # the campaign's, not just ours
            loop.store.set_campaign_status(loop.campaign.id, status, reason)
        return shared_state(loop.config, loop.store.trials(loop.campaign.id)).slots

    def end_line(self, status: CampaignStatus, reason: str) -> str:
        return f"worker {self.name} {status}: {reason}"

    def rejoin_command(self, loop: LoopView) -> str:
        """How to start this worker again (a worker is not resumed: it joins again)."""
        db = loop.store.url.render_as_string(hide_password=True)
        where = loop.config.source if loop.config.source is not None else "FILE"
        return f"tentacle run {where} --worker {self.name} --db {db}"

    def restart_hint(self, loop: LoopView) -> str:
        return f"rejoin with: {self.rejoin_command(loop)}"

    def resume_hint(self, loop: LoopView) -> str:
        # A worker rejoins rather than resumes; its trial is settled and re-run by whichever
        # worker claims next.
        return f"reconnect the rig, then rejoin: {self.rejoin_command(loop)} (its trial is re-run)"


__all__ = ["Chosen", "Claimed", "LoopView", "Next", "SingleRig", "Stop", "TrialSource", "Wait"]
