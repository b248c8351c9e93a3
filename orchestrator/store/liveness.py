"""Is a lease's owner alive? Pure judgement, no database (``quick.py`` uses it too).

A lease is alive while it is not released and its ``expires_at`` (the last heartbeat plus
the owner's grace period) lies ahead. On the owner's own host one more fact is known for
certain: a process id that no longer exists cannot renew anything, so its lease is stale at
once (what makes ``kill -9`` then ``resume`` work without waiting out the grace period). A
live process id may be a reused one, so it proves nothing: then only the clock decides.
"""

from __future__ import annotations

import datetime as dt
import os
import socket

from orchestrator.trial_state import CampaignStatus

HELD, STALE, RELEASED = "held", "stale", "released"


def this_host() -> str:
    return socket.gethostname()


def pid_alive(pid: int) -> bool:
    """Whether a process with this id exists on this host (signal 0 probes, sends nothing)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # exists, owned by someone else
    return True


def lease_state(
    host: str,
    pid: int,
    expires_at: dt.datetime,
    released_at: dt.datetime | None,
    now: dt.datetime,
) -> str:
    """``held``, ``stale`` (the owner stopped renewing it, or died) or ``released``."""
    if released_at is not None:
        return RELEASED
    if now >= expires_at:
        return STALE
    if host == this_host() and not pid_alive(pid):
        return STALE
    return HELD


def shown_status(status: str, lease: str | None) -> str:
    """A campaign's status as listings show it: ``running`` whose lease nobody renews any
    more (the process died without recording its end) is ``stale``, not running forever."""
    if status == CampaignStatus.RUNNING and lease in (STALE, RELEASED):
        return STALE
    return status
