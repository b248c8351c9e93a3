"""The workers of shared campaigns as ``tentacle results list`` reads them (JSON-ready dicts;
the table is orchestrator/reports/tables.py's ``print_workers``: the store prints nothing).

Read two ways, like the rest of the listing: through the Store (any database), or with plain
``sqlite3`` for the fast path of an SQLite file (store/quick.py). A campaign run by workers
has no campaign-wide lease; its liveness is its workers': ``held`` while any of them renews
its heartbeat, else ``stale`` (so a campaign whose workers all died shows as stale, not
running for ever).
"""

from __future__ import annotations

import datetime as dt
import sqlite3
from typing import TYPE_CHECKING, Any

from orchestrator.store.liveness import HELD, RELEASED, STALE, lease_state
from orchestrator.trial_state import TrialStatus

if TYPE_CHECKING:
    from orchestrator.store.workers import WorkerState


def _iso(value: dt.datetime) -> str:
    return value.replace(tzinfo=dt.UTC).isoformat()


def worker_json(w: WorkerState) -> dict[str, Any]:
    return {
        "name": w.name,
        "host": w.host,
        "rig": w.rig,
        "state": w.state,
        "last_heartbeat": _iso(w.heartbeat_at),
        "running_trial": w.running_index,
    }


def campaign_liveness(lease: str | None, workers: list[dict[str, Any]]) -> str | None:
    """The campaign's lease state, or its workers' when it is run by workers."""
    if lease is not None or not workers:
        return lease
    states = {w["state"] for w in workers}
    if HELD in states:
        return HELD
    return STALE if STALE in states else RELEASED


def quick_workers(con: sqlite3.Connection) -> dict[int, list[dict[str, Any]]]:
    """campaign id -> its workers, straight from an SQLite file (none before revision 0003)."""
    has = con.execute(
        "SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'campaign_workers'"
    ).fetchone()
    if not has:
        return {}
    now = dt.datetime.now(dt.UTC).replace(tzinfo=None)
    running = {
        (cid, worker): index
        for cid, worker, index in con.execute(
            'SELECT l.campaign_id, l.worker, t."index" FROM trial_leases l JOIN trials t '
            "ON t.id = l.trial_id WHERE l.released_at IS NULL AND t.status = ?",
            (TrialStatus.RUNNING.value,),
        )
    }
    out: dict[int, list[dict[str, Any]]] = {}
    for cid, name, host, pid, rig, beat, expires, stopped in con.execute(
        "SELECT campaign_id, name, host, pid, rig, heartbeat_at, expires_at, stopped_at "
        "FROM campaign_workers ORDER BY campaign_id, name"
    ):
        gone = None if stopped is None else dt.datetime.fromisoformat(stopped)
        state = lease_state(host, pid, dt.datetime.fromisoformat(expires), gone, now)
        out.setdefault(cid, []).append(
            {
                "name": name,
                "host": host,
                "rig": rig,
                "state": state,
                "last_heartbeat": _iso(dt.datetime.fromisoformat(beat)),
                "running_trial": None if state == RELEASED else running.get((cid, name)),
            }
        )
    return out
