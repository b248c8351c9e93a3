"""The rig's life during one run: connect and announce it, reconnect after a loss, park it.

A rig lost mid-trial is not the setting's fault: the attempt is kept ``interrupted`` and
re-run; the run reconnects once per loss, or stops resumably (docs/campaigns.md). An
emergency stop is waited out: the run alerts, then polls the device until the switch is
released (``rig.timeouts.estop_wait_s``), and goes on. The servo is parked on every exit
path, and what is true about it after an abort is said in words.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

from orchestrator.campaign.setup import open_rig
from orchestrator.campaign.trial_measure import Verdict
from orchestrator.config import CampaignConfig
from orchestrator.console.display import Progress
from orchestrator.errors import RunFailed
from orchestrator.protocols import Rig

log = logging.getLogger("tentacle.campaign")
ESTOP_POLL_S = 0.25  # how often a held emergency stop is looked at


@dataclass
class RigLoss:
    """The rig lost during this run: the trial's reason, and losses in a row (this run only).

    Not kept in the database on purpose: a resume starts after the rig was fixed, so
    earlier losses say nothing about the rig it talks to now.
    """

    pending: str | None = None  # a loss not yet recovered from
    came_back: bool = False  # the port came back within the trial (nothing to reconnect)
    held: bool = False  # the loss is the emergency stop: wait for its release
    in_a_row: int = 0

    def note(self, verdict: Verdict) -> None:
        """Count a settled attempt: a rig-lost one waits for :meth:`RigSession.recover`."""
        if verdict.came_back:
            self.came_back = True
        if not verdict.rig_lost:
            self.in_a_row = 0
            return
        self.pending = verdict.reason
        self.held = verdict.held


class RigSession:
    """Holds the rig of a run (``rig`` is None until connected, and after it is closed)."""

    def __init__(
        self,
        config: CampaignConfig,
        progress: Progress,
        event: Callable[[str, int], None],
        resume_hint: Callable[[], str],
    ) -> None:
        self.config = config
        self.progress = progress
        self._event = event
        self._resume_hint = resume_hint  # "reconnect the rig, then: tentacle resume ..."
        self.rig: Rig | None = None
        self.loss = RigLoss()
        self._announced = False
        self._was_connected = False  # since this process started (the servo may move)
        self._park_error = ""

    def attach(self, rig: Rig | None) -> None:
        """Use a rig opened already (run_campaign opens it before the database)."""
        self.rig = rig
        self._announced = False

    def ensure(self) -> Rig:
        """The connected rig, opened if nobody did, announced once."""
        if self.rig is None:
            self.progress.rig_status = f"connecting to {self.config.rig.port}"
            self.rig = open_rig(self.config)
            self._announced = False
        if not self._announced:
            self._announced = True
            self._was_connected = True
            firmware = getattr(self.rig.identity, "firmware", "") or "connected"
            self.progress.rig_status = f"{self.config.rig.port}: {firmware}"
            self._event(f"rig connected: {self.progress.rig_status}", logging.INFO)
        return self.rig

    def recover(self, stop_requested: bool) -> None:
        """After a trial lost the rig: reconnect once, or stop the run (it stays resumable).

        Bounded: one reconnect (the driver's ``reconnect_budget_s``) per loss, and
        ``failure_budget.max_consecutive`` losses in a row in this run stop it.
        """
        from drivers.errors import RigError

        if stop_requested:
            return  # the user asked to stop: no reconnect wait first (the slot stays to re-run)
        loss = self.loss
        reason, loss.pending = loss.pending, None
        came_back, loss.came_back = loss.came_back, False
        if loss.held:  # the operator's stop, not a failing rig: not a loss in a row
            loss.held = False
            self._wait_for_release(reason or "emergency stop")
            return
        loss.in_a_row += 1
        limit = self.config.failure_budget.max_consecutive
        again = self._resume_hint()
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

    def _wait_for_release(self, reason: str) -> None:
        """The e-stop is pressed: alert, then poll the device (its state leaves FAULT when
        the switch is released) for at most ``rig.timeouts.estop_wait_s``."""
        from drivers.errors import RigError
        from drivers.protocol import DeviceState
        from orchestrator import alerts

        wait_s = self.config.rig.timeouts.estop_wait_s
        self.progress.rig_status = "emergency stop: waiting for its release"
        self._event(f"{reason}; waiting up to {wait_s:g} s for its release", logging.WARNING)
        alerts.notify(self.config.alerts, "estop", self.config.name, reason)
        deadline = time.monotonic() + wait_s
        while True:
            try:
                state = self.ensure().status().state
            except RigError as exc:
                raise RunFailed(f"{reason}; the rig stopped answering ({exc}); "
                                f"{self._resume_hint()}") from None  # fmt: skip
            if state is not DeviceState.FAULT:
                break
            if time.monotonic() >= deadline:
                raise RunFailed(
                    f"{reason}; still held after {wait_s:g} s (rig.timeouts.estop_wait_s): "
                    f"release it; {self._resume_hint()}"
                )
            time.sleep(ESTOP_POLL_S)
        self.progress.rig_status = f"{self.config.rig.port}: emergency stop released"
        self._event("emergency stop released: going on", logging.WARNING)

    def park_now(self) -> bool:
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

    def servo_after_abort(self, parked: bool) -> str:
        """What is true about the servo after an abort, for the person who pressed Ctrl-C."""
        watchdog = "the device's watchdog parks it 1 s after the host falls silent"
        if parked:
            return "servo parked"
        if self.rig is not None:  # connected, but PARK went unanswered (the port is failing)
            return f"parking the servo failed ({self._park_error}): {watchdog}"
        if self._was_connected:  # dropped after its port was lost, mid-campaign
            return f"the rig's port is lost, so the servo could not be parked from here: {watchdog}"
        return "the rig was not connected yet: servo not moved"

    def shutdown(self) -> None:
        """Park and close on every exit path (the device's watchdog parks it as well)."""
        if self.rig is None:
            return
        self.park_now()
        try:
            self.rig.close()
        except Exception as exc:
            log.error("closing the rig failed: %s", exc)
        self.rig = None
        self.progress.rig_status = "parked and closed"
