"""What a worker runs next on a shared campaign: the decision made under the claim's lock.

Called by ``store.claims.claim_trial`` with every attempt of the campaign (stale ones
already settled) and the attempts still running elsewhere. The rules are the single-rig
runner's (slots.slot_state), with the running slots counted:

- a slot whose last attempt is running is *pending*: not finished, not an observation, its
  setting handed to the proposer as pending (orchestrator/optimiser/pending.py);
- the budget counts finished slots plus running ones, so it is never overrun; at most
  ``budget.max_concurrent`` trials run at once;
- an interrupted slot (a worker died, a rig was lost) is re-run first, with the same setting
  and proposal details, exactly as a single rig re-runs it on resume;
- every new proposal stores what it was computed from (``computed_from``: the trial ids of
  the observations it saw, the pending settings with their trial ids and workers, the warm
  start, the rig it is for), so it can be re-derived afterwards:
  ``Proposer.propose(observations, warm_start, pending, pending_rigs=..., rig=...)`` on those
  rows gives it again (the proposer is a pure function of its arguments);
- with ``rigs.cross_check_every`` a worker's due slot re-measures another rig's best setting
  instead (orchestrator/campaign/cross_check.py), when there is one.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

from orchestrator.campaign.slots import wave_of
from orchestrator.errors import RunFailed
from orchestrator.store.claims import NewTrial, NoTrial
from orchestrator.trial_state import OPEN_STATUSES, TrialStatus

if TYPE_CHECKING:
    from orchestrator.config import CampaignConfig
    from orchestrator.store.records import TrialRecord
    from orchestrator.store.researcher import Queued


@dataclasses.dataclass(frozen=True)
class SharedState:
    """The campaign as a claim sees it: the single-rig slot state plus what runs now."""

    slots: Any  # slots.SlotState of the slots that are not running
    running: list[TrialRecord]  # the last attempt of each running slot
    next_index: int


def shared_state(config: CampaignConfig, trials: Sequence[TrialRecord]) -> SharedState:
    from orchestrator.campaign.slots import slot_state

    last: dict[int, TrialRecord] = {}
    for t in trials:
        last[t.index] = t
    busy = {i for i, t in last.items() if t.status in OPEN_STATUSES}
    settled = [t for t in trials if t.index not in busy]
    return SharedState(
        slots=slot_state(config, settled),
        running=[last[i] for i in sorted(busy)],
        next_index=(max(last) + 1) if last else 0,
    )


class Chooser:
    """``choose(trials, running)`` for ``claim_trial``; keeps the proposer between claims."""

    def __init__(
        self,
        config: CampaignConfig,
        proposer: Any,
        worker: str | None = None,
        queued: Callable[[], Queued | None] | None = None,
    ) -> None:
        from orchestrator.campaign.setup import build_search_space

        self.config = config
        self.proposer = proposer
        self.worker = worker  # this worker's name: the rig a proposal is for
        self.queued = queued  # the next enqueued setting, read at each new slot
        self.space = build_search_space(config)
        self.last_state: SharedState | None = None

    def __call__(
        self, trials: Sequence[TrialRecord], _running: Sequence[Any]
    ) -> NewTrial | NoTrial:
        cfg = self.config
        state = shared_state(cfg, trials)
        self.last_state = state
        slots = state.slots
        fb = cfg.failure_budget
        if slots.consecutive_failures >= fb.max_consecutive:
            raise RunFailed(
                f"{slots.consecutive_failures} trials failed in a row "
                f"(failure_budget.max_consecutive = {fb.max_consecutive})"
            )
        if slots.total_failures >= fb.max_total:
            raise RunFailed(
                f"{slots.total_failures} trials failed in all "
                f"(failure_budget.max_total = {fb.max_total})"
            )
        n_running = len(state.running)
        budget = cfg.budget
        if budget.max_trials is not None and slots.finished_slots >= budget.max_trials:
            return NoTrial(f"budget reached: {budget.max_trials} trials", final=n_running == 0)
        if budget.max_hours is not None and slots.wall_seconds >= budget.max_hours * 3600.0:
            return NoTrial(
                f"budget reached: {budget.max_hours:g} hours of trials", final=n_running == 0
            )
        if n_running >= budget.max_concurrent:
            return NoTrial(f"{n_running} trial(s) running: budget.max_concurrent", final=False)
        if slots.retry is not None:
            return self._rerun(slots.retry)
        if budget.max_trials is not None and slots.finished_slots + n_running >= budget.max_trials:
            return NoTrial("the rest of the budget is running on other workers", final=False)
        queued = self.queued() if self.queued is not None else None
        if queued is not None:  # before the optimiser (taken with the claim's insert)
            from orchestrator.store.researcher import queued_proposal

            f, a = queued.frequency_hz, queued.amplitude_deg
            return self._new(state.next_index, f, a, queued_proposal(queued))
        return self._propose(state, trials)

    def _rerun(self, retry: TrialRecord) -> NewTrial:
        proposal = dict(retry.proposal or {})
        proposal["rerun_of"] = {
            "trial_id": retry.id,
            "status": retry.status,
            "reason": retry.reason,
        }
        return self._new(retry.index, retry.frequency_hz, retry.amplitude_deg, proposal)

    def _propose(self, state: SharedState, trials: Sequence[TrialRecord]) -> NewTrial | NoTrial:
        from orchestrator.campaign import cross_check
        from orchestrator.optimiser import SearchExhausted, Setting

        slots = state.slots
        if self.worker is not None and cross_check.due(self.config, trials, self.worker):
            checked = cross_check.target(self.config, self.space, trials, self.worker)
            if checked is not None:
                done = sum(1 for o in slots.observations if o.status == TrialStatus.COMPLETED)
                details = cross_check.proposal(self.config, checked, done)
                details["computed_from"] = self._computed_from(state, trials)
                f, a = checked.frequency_hz, checked.amplitude_deg
                return self._new(state.next_index, f, a, details)
        # A search over the wave hands on each running trial's whole wave (none otherwise).
        pending = [Setting(t.frequency_hz, t.amplitude_deg, **wave_of(t)) for t in state.running]
        try:
            proposal = self.proposer.propose(
                slots.observations,
                slots.warm_start,
                pending,
                pending_rigs=[t.worker for t in state.running],
                rig=self.worker,
            )
        except SearchExhausted as exc:
            if pending:  # a running trial may fail and free its setting: wait for them
                return NoTrial(f"nothing new to propose while {len(pending)} run", final=False)
            return NoTrial(f"search exhausted: {exc}", final=True)
        details = proposal.to_dict()
        details["computed_from"] = self._computed_from(state, trials)
        s = proposal.setting
        return self._new(state.next_index, s.frequency_hz, s.amplitude_deg, details)

    def _computed_from(self, state: SharedState, trials: Sequence[TrialRecord]) -> dict[str, Any]:
        """What the proposal saw: enough to compute it again (module docstring)."""
        return {
            "observed_trial_ids": _observed_ids(trials),
            "pending": [
                {
                    "trial_id": t.id,
                    "frequency_hz": t.frequency_hz,
                    "amplitude_deg": t.amplitude_deg,
                    "worker": t.worker,
                    **wave_of(t),
                }
                for t in state.running
            ],
            "warm_start": state.slots.warm_start,
            "rig": self.worker,  # the rig the proposal is for (propose's ``rig``)
        }

    def _new(self, index: int, f_hz: float, a_deg: float, proposal: dict[str, Any]) -> NewTrial:
        cfg = self.config
        status = TrialStatus.PROPOSED if cfg.optimiser.approve else TrialStatus.RUNNING
        ratio, offset = f_hz / cfg.f0_hz, cfg.offset_deg_for(a_deg)
        own = (proposal.get("setting") or {}).get("offset_deg")  # a search over the wave's
        offset = offset if own is None else float(own)
        return NewTrial(index, f_hz, a_deg, ratio, offset, proposal, status)


def _observed_ids(trials: Sequence[TrialRecord]) -> list[int]:
    """The trial ids the proposer's history came from: the last attempt of each slot that is
    neither running nor waiting for a re-run (completed, abandoned, or failed for good),
    nor excluded (``results exclude``); imported trials are among them."""
    last: dict[int, TrialRecord] = {}
    for t in trials:
        last[t.index] = t
    return [
        t.id
        for _, t in sorted(last.items())
        if t.status not in (*OPEN_STATUSES, TrialStatus.INTERRUPTED) and t.excluded is None
    ]
