"""One worker's side of a shared campaign: join, claim, renew, finish, leave (on a Store).

The rules live in claims.py (the claim, stale trials, fencing) and workers.py (the worker
registry); this class runs them in the Store's transactions and keeps what this process
holds: its membership, the trial it runs and that trial's fence. A :class:`Beat` thread
renews both while the rig works; a renewal that finds the trial taken sets ``lost``.
"""

from __future__ import annotations

import logging
import threading
from typing import TYPE_CHECKING

from orchestrator.store import claims, workers

if TYPE_CHECKING:
    from orchestrator.store.store import Store

log = logging.getLogger("tentacle.worker")


class Coordinator:
    def __init__(self, store: Store, campaign_id: int, info: claims.WorkerInfo) -> None:
        self.store = store
        self.campaign_id = campaign_id
        self.info = info
        self.member: workers.Membership | None = None
        self.current: claims.Claim | None = None
        self._fence: claims.TrialFence | None = None
        self._lock = threading.Lock()  # the heartbeat and the loop share ``current``
        self.lost = threading.Event()

    def join(self) -> workers.Membership:
        with self.store.writing(fenced=False) as s:
            self.member = workers.join(s, self.campaign_id, self.info)
        return self.member

    def claim(self, choose: claims.Choose) -> claims.Claim | claims.NoTrial:
        """The next trial (its fence now guards every write of the Store), or why none."""
        got = claims.claim_trial(self.store, self.campaign_id, self.info, choose)
        if isinstance(got, claims.Claim):
            with self._lock:
                self.current = got
                self.lost.clear()
                self._fence = claims.TrialFence(got)
                self.store.fences.append(self._fence)
        return got

    def finished(self) -> None:
        """The trial is closed (or lost): stop fencing and renewing it, end its lease."""
        with self._lock:
            claim, fence = self.current, self._fence
            self.current = self._fence = None
        if fence is not None and fence in self.store.fences:
            self.store.fences.remove(fence)
        if claim is not None:
            with self.store.writing(fenced=False) as s:
                claims.release_trial(s, claim)

    def renew(self) -> None:
        """One heartbeat: the worker's row and the running trial's lease."""
        with self._lock:
            claim = self.current
        with self.store.writing(fenced=False) as s:
            if self.member is not None:
                workers.renew(s, self.member)
            if claim is not None and not claims.renew_trial(s, claim):
                self.lost.set()
                log.error("worker %s lost the lease of trial %d", self.info.name, claim.index)

    def leave(self) -> None:
        if self.member is None:
            return
        with self.store.writing(fenced=False) as s:
            workers.leave(s, self.member)
        self.member = None


class Beat:
    """Calls ``coordinator.renew()`` every quarter of the grace period from a daemon thread.

    A failed renewal (the server briefly unreachable) is logged and retried at the next beat;
    the grace period covers a few missed ones.
    """

    def __init__(self, coordinator: Coordinator) -> None:
        self.coordinator = coordinator
        self.interval_s = max(coordinator.info.grace_seconds / 4.0, 0.05)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="worker-heartbeat", daemon=True)

    def start(self) -> Beat:
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.wait(self.interval_s):
            try:
                self.coordinator.renew()
            except Exception as exc:
                log.warning("worker heartbeat failed: %s", exc)

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
