"""The approval gate (``optimiser.approve: true``): a proposal waits for a researcher.

With the gate on, each trial is begun ``proposed`` (nothing sent to the rig; the servo
stays parked) and :meth:`ApprovalGate.wait` asks for an approval in the database
(store/researcher.py), then polls it:

- ``tentacle approve CAMPAIGN``: the trial starts (``running``) and is measured;
- ``tentacle approve CAMPAIGN --reject REASON``: the attempt is closed ``abandoned`` with the
  reason, so the optimiser's next proposal avoids that setting, as it avoids every abandoned
  one (the rejected slot counts as one of ``budget.max_trials``' slots);
- nothing within ``optimiser.approve_timeout_s``: the attempt is closed ``interrupted`` and
  the campaign pauses (stopped, exit 3); a resume proposes the same setting again (its slot
  is re-run) and asks again;
- a Ctrl-C or SIGTERM while waiting: the attempt is closed ``interrupted`` and the run stops
  as it would after a trial.

An enqueued setting (the researcher's own) and a re-run of a slot approved before start at
once. When an approval starts waiting the ``approval`` alert is sent (orchestrator/alerts.py).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

from orchestrator import alerts
from orchestrator.console.display import setting_text
from orchestrator.store import researcher
from orchestrator.trial_state import ApprovalState, CampaignStatus, TrialStatus

if TYPE_CHECKING:
    from orchestrator.campaign.trial_sources import Chosen, LoopView, Stop

log = logging.getLogger("tentacle.campaign")
PAUSED_EXIT = 3  # the campaign paused: a proposal went unapproved (resumable)


@dataclasses.dataclass(frozen=True)
class Closed:
    """The gate closed the attempt without measuring it; ``stop`` ends the run."""

    stop: Stop | None = None


class ApprovalGate:
    def __init__(
        self,
        timeout_s: float,
        poll_s: float,
        *,
        worker: str | None = None,
        sleep: Callable[[float], None] = time.sleep,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.timeout_s = timeout_s
        self.poll_s = poll_s
        self.worker = worker
        self._sleep = sleep
        self._clock = clock

    def wait(self, loop: LoopView, chosen: Chosen, trial_id: int) -> Closed | None:
        """None: the trial is running now, to be measured; else how it was closed."""
        store, cid = loop.store, loop.campaign.id
        if chosen.proposal.phase == researcher.ENQUEUED or researcher.slot_approved(
            store, cid, chosen.index
        ):
            store.start_trial(trial_id)
            return None
        s = chosen.proposal.setting
        asked = researcher.request_approval(
            store, cid, trial_id, chosen.index, (s.frequency_hz, s.amplitude_deg), self.worker
        )
        text = setting_text(s.frequency_hz, s.amplitude_deg, loop.config.f0_hz)
        name = loop.config.name
        loop.event(
            f"trial {chosen.index} waits for approval: {text} (tentacle approve {name}, "
            f"or --reject REASON)"
        )
        alerts.notify(loop.config.alerts, "approval", name, f"trial {chosen.index}: {text}")
        end = self._clock() + self.timeout_s
        while True:
            got = researcher.approval(store, asked.id)
            if got.state is not ApprovalState.WAITING:
                return self._decided(loop, chosen, trial_id, got)
            if loop.guard.stop_requested:
                researcher.time_out(store, asked.id, f"stopped by {loop.guard.signal_name}")
                store.mark_trial(trial_id, TrialStatus.INTERRUPTED, "stopped waiting for approval")
                return Closed()  # the loop's next turn stops: the stop is asked for
            if self._clock() >= end:
                return self._timed_out(loop, chosen, trial_id, asked.id)
            self._sleep(self.poll_s)

    def _decided(
        self, loop: LoopView, chosen: Chosen, trial_id: int, got: researcher.Approval
    ) -> Closed | None:
        if got.state is ApprovalState.APPROVED:
            loop.store.start_trial(trial_id)
            loop.event(f"trial {chosen.index} approved by {got.decided_by}")
            return None
        why = f"rejected by {got.decided_by}" + (f": {got.reason}" if got.reason else "")
        loop.store.mark_trial(trial_id, TrialStatus.ABANDONED, why)
        loop.event(f"trial {chosen.index} {why}; proposing again without it")
        return Closed()

    def _timed_out(
        self, loop: LoopView, chosen: Chosen, trial_id: int, approval_id: int
    ) -> Closed | None:
        from orchestrator.campaign.trial_sources import Stop

        why = f"no approval within optimiser.approve_timeout_s = {self.timeout_s:g} s"
        got = researcher.time_out(loop.store, approval_id, why)
        if got.state is not ApprovalState.TIMED_OUT:  # decided at the last moment
            return self._decided(loop, chosen, trial_id, got)
        loop.store.mark_trial(trial_id, TrialStatus.INTERRUPTED, why)
        reason = f"paused: trial {chosen.index} waited for approval: {why}"
        return Closed(Stop(CampaignStatus.STOPPED, reason, PAUSED_EXIT))
