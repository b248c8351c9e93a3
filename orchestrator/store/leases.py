"""Campaign leases: one process runs a campaign at a time, and a dead one is taken over.

A running campaign holds a row in ``campaign_leases`` (owner, fencing token, heartbeat,
expiry). Claiming it is one write transaction: read the row (``FOR UPDATE`` where the
database has row locks; SQLite's ``BEGIN IMMEDIATE`` already serialises writers), then a
conditional INSERT (the unique ``(campaign_id, scope)`` refuses a second one) or a
conditional UPDATE (``WHERE token = <the token read>``), so two processes can never both
win. The holder renews ``expires_at`` from a heartbeat thread; every write it makes checks
its token first (fencing), so a process that lost its lease (stopped for longer than the
grace period, then woken) cannot overwrite what its successor wrote.

Several workers on one campaign (issue 18) can lease narrower scopes in the same table; the
claim, renewal and fencing rules stay the same.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import logging
import os
import threading
import uuid
from typing import TYPE_CHECKING, Any

from sqlalchemy import select, update
from sqlalchemy.exc import IntegrityError

from orchestrator.errors import RunFailed, UserInputError
from orchestrator.store.liveness import HELD, lease_state, this_host
from orchestrator.store.models import CampaignLease

if TYPE_CHECKING:
    from sqlalchemy.orm import Session

log = logging.getLogger("tentacle.lease")

CAMPAIGN_SCOPE = "campaign"
DEFAULT_GRACE_S = 60.0  # no heartbeat for this long: the owner is taken for dead


class LeaseHeld(UserInputError):
    """Another live process holds the campaign (the CLI exits with 2)."""


class LeaseLost(RunFailed):
    """This process's lease was taken over: it stopped renewing for longer than the grace
    period (suspended, or cut off from the database). The CLI exits with 1."""


@dataclasses.dataclass(frozen=True)
class Lease:
    """The lease this process holds: enough to renew, fence and release it."""

    id: int
    campaign_id: int
    owner: str
    token: int
    grace_seconds: float
    taken_over: str | None = None  # the previous owner's description, when it was stale


@dataclasses.dataclass(frozen=True)
class LeaseInfo:
    """A lease as a reader sees it (``results list``)."""

    owner: str
    host: str
    pid: int
    heartbeat_at: dt.datetime
    expires_at: dt.datetime
    released_at: dt.datetime | None
    state: str  # held, stale, released


def new_owner() -> str:
    """This process's name in a lease: host, pid and a random part (pids are reused)."""
    return f"{this_host()}:{os.getpid()}:{uuid.uuid4().hex[:8]}"


def _now() -> dt.datetime:
    return dt.datetime.now(dt.UTC).replace(tzinfo=None)


def describe(row: CampaignLease, now: dt.datetime) -> str:
    age = (now - row.heartbeat_at).total_seconds()
    return f"process {row.pid} on {row.host} (last heartbeat {age:.0f} s ago)"


def claim(s: Session, campaign_id: int, owner: str, grace_s: float) -> Lease:
    """Take the campaign's lease inside the caller's write transaction, or raise LeaseHeld.
    (Whether workers share the campaign is the caller's check: store/campaigns.py.)"""
    now = _now()
    expires = now + dt.timedelta(seconds=grace_s)
    host, pid = this_host(), os.getpid()
    stmt = select(CampaignLease).where(
        CampaignLease.campaign_id == campaign_id, CampaignLease.scope == CAMPAIGN_SCOPE
    )
    row = s.scalar(stmt.with_for_update())
    if row is None:
        row = CampaignLease(
            campaign_id=campaign_id,
            scope=CAMPAIGN_SCOPE,
            owner=owner,
            host=host,
            pid=pid,
            token=1,
            grace_seconds=grace_s,
            acquired_at=now,
            heartbeat_at=now,
            expires_at=expires,
        )
        s.add(row)
        try:
            s.flush()
        except IntegrityError:  # a concurrent claim inserted first (no row lock to wait on)
            raise LeaseHeld("another process claimed the campaign at the same moment") from None
        return Lease(row.id, campaign_id, owner, 1, grace_s)
    state = lease_state(row.host, row.pid, row.expires_at, row.released_at, now)
    if state == HELD and row.owner != owner:
        raise LeaseHeld(
            f"it is being run by {describe(row, now)}; its lease lasts until "
            f"{row.expires_at:%Y-%m-%d %H:%M:%S} UTC unless renewed"
        )
    previous = None if state != "stale" else describe(row, now)
    old_token = row.token
    done = s.execute(
        update(CampaignLease)
        .where(CampaignLease.id == row.id, CampaignLease.token == old_token)
        .values(
            owner=owner,
            host=host,
            pid=pid,
            token=old_token + 1,
            grace_seconds=grace_s,
            acquired_at=now,
            heartbeat_at=now,
            expires_at=expires,
            released_at=None,
        )
        .execution_options(synchronize_session=False)
    )
    if done.rowcount != 1:  # type: ignore[attr-defined]
        raise LeaseHeld("another process claimed the campaign at the same moment")
    return Lease(row.id, campaign_id, owner, old_token + 1, grace_s, previous)


def renew_row(s: Session, key: Any, value: int, token: int, grace_seconds: float) -> bool:
    """Push a lease row's expiry on (``key == value`` at ``token``, not released); False when
    it is no longer ours. One rule for the campaign's lease and each trial's (claims.py)."""
    now = _now()
    model = key.class_
    done = s.execute(
        update(model)
        .where(key == value, model.token == token, model.released_at.is_(None))
        .values(heartbeat_at=now, expires_at=now + dt.timedelta(seconds=grace_seconds))
        .execution_options(synchronize_session=False)
    )
    return bool(done.rowcount == 1)  # type: ignore[attr-defined]


def release_row(s: Session, key: Any, value: int, token: int) -> None:
    """End a lease row held at ``token``: no longer renewed, never taken over."""
    now = _now()
    s.execute(
        update(key.class_)
        .where(key == value, key.class_.token == token)
        .values(released_at=now, expires_at=now)
        .execution_options(synchronize_session=False)
    )


def renew(s: Session, lease: Lease) -> bool:
    """Push the expiry on; False when the lease is no longer ours."""
    return renew_row(s, CampaignLease.id, lease.id, lease.token, lease.grace_seconds)


def check(s: Session, lease: Lease) -> None:
    """Fencing: raise LeaseLost unless the lease is still ours (run in every write)."""
    token = s.scalar(
        select(CampaignLease.token).where(
            CampaignLease.id == lease.id, CampaignLease.released_at.is_(None)
        )
    )
    if token != lease.token:
        raise LeaseLost(
            "this process lost the campaign's lease (it did not renew it for "
            f"{lease.grace_seconds:g} s, and another process took the campaign over)"
        )


def release(s: Session, lease: Lease) -> None:
    release_row(s, CampaignLease.id, lease.id, lease.token)


def info(s: Session, campaign_id: int) -> LeaseInfo | None:
    row = s.scalar(
        select(CampaignLease).where(
            CampaignLease.campaign_id == campaign_id, CampaignLease.scope == CAMPAIGN_SCOPE
        )
    )
    if row is None:
        return None
    state = lease_state(row.host, row.pid, row.expires_at, row.released_at, _now())
    return LeaseInfo(
        row.owner, row.host, row.pid, row.heartbeat_at, row.expires_at, row.released_at, state
    )


class Heartbeat:
    """Renews a lease from a daemon thread every quarter of its grace period.

    A failed renewal (the database briefly locked, a full disk) is logged and retried at the
    next beat; a renewal that finds the lease taken sets ``lost`` and stops. The runner
    checks ``lost`` between trials, and the store's fencing refuses any write regardless.
    """

    def __init__(self, store: Any, lease: Lease) -> None:
        self.store = store
        self.lease = lease
        self.lost = threading.Event()
        self._stop = threading.Event()
        self.interval_s = max(lease.grace_seconds / 4.0, 0.05)
        self._thread = threading.Thread(target=self._beat, name="lease-heartbeat", daemon=True)

    def start(self) -> Heartbeat:
        self._thread.start()
        return self

    def _beat(self) -> None:
        while not self._stop.wait(self.interval_s):
            try:
                if not self.store.renew_lease(self.lease):
                    self.lost.set()
                    log.error("lease on campaign %d lost", self.lease.campaign_id)
                    return
            except Exception as exc:  # retried at the next beat; the grace period covers it
                log.warning("lease heartbeat failed: %s", exc)

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
