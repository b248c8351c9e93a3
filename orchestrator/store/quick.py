"""A fast read of the campaign list straight from an SQLite file (stdlib ``sqlite3``).

``tentacle results list`` is the command people type to see what is there; importing
SQLAlchemy's ORM and numpy costs most of its start-up, so for an SQLite file it reads the
two small aggregates it needs with plain parameter-free SQL instead. It applies the same
schema-revision rule as the Store (an unknown, newer revision is refused) and never creates
a file. Other database URLs go through the Store.
"""

from __future__ import annotations

import datetime as dt
import sqlite3
from pathlib import Path
from typing import Any
from urllib.parse import quote

from orchestrator.store.diagnose import explain_database_error
from orchestrator.store.liveness import lease_state, shown_status
from orchestrator.store.schema import SchemaTooNew, check_revision

BUSY_TIMEOUT_S = 30.0


class QuickReadError(Exception):
    """The file is missing or is not a tentacle results database."""


def _iso(text: str | None) -> str | None:
    if text is None:
        return None
    return dt.datetime.fromisoformat(text).replace(tzinfo=dt.UTC).isoformat()


def list_campaigns(path: Path) -> list[dict[str, Any]]:
    """Campaign summaries as ``orchestrator.store.views.campaign_json`` writes them."""
    if not path.is_file():
        raise QuickReadError(f"no database at {path} (run a campaign first, or name one with --db)")
    try:
        # Read-only: listing a database never creates, converts or upgrades anything.
        uri = f"file:{quote(str(path.resolve()))}?mode=ro"
        con = sqlite3.connect(uri, uri=True, timeout=BUSY_TIMEOUT_S)
    except sqlite3.Error as exc:
        raise QuickReadError(f"cannot open {path}: {exc}") from None
    try:
        try:
            versions = [r[0] for r in con.execute("SELECT version_num FROM alembic_version")]
        except sqlite3.DatabaseError as exc:
            if "no such table" in str(exc):
                raise QuickReadError(f"{path} is not a tentacle results database") from None
            raise QuickReadError(
                explain_database_error("cannot open", str(path), path, exc)
            ) from None

        if len(versions) != 1:
            raise QuickReadError(f"{path}: expected one schema revision, found {versions}")
        try:
            check_revision(versions[0])
        except SchemaTooNew as exc:
            raise QuickReadError(f"{path}: {exc}") from None
        try:
            return _summaries(con)
        except sqlite3.DatabaseError as exc:
            raise QuickReadError(
                explain_database_error("read from", str(path), path, exc)
            ) from None
    finally:
        con.close()


def _summaries(con: sqlite3.Connection) -> list[dict[str, Any]]:
    counts: dict[int, dict[str, int]] = {}
    for cid, status, n in con.execute(
        "SELECT campaign_id, status, count(*) FROM trials GROUP BY campaign_id, status"
    ):
        counts.setdefault(cid, {})[status] = n
    from orchestrator.store.worker_views import campaign_liveness, quick_workers

    leases = _lease_states(con)
    workers = quick_workers(con)
    for cid, found in workers.items():
        leases[cid] = campaign_liveness(leases.get(cid), found)  # type: ignore[assignment]
    out = []
    for row in con.execute(
        "SELECT id, name, status, status_reason, config_hash, software_version, "
        "created_at, updated_at FROM campaigns ORDER BY created_at, id"
    ):
        by = counts.get(row[0], {})
        out.append(
            {
                "name": row[1],
                "status": shown_status(row[2], leases.get(row[0])),
                "status_reason": row[3],
                "config_hash": row[4],
                "software_version": row[5],
                "created_at": _iso(row[6]),
                "updated_at": _iso(row[7]),
                "trials": sum(by.values()),
                "trials_by_status": dict(sorted(by.items())),
                "lease": leases.get(row[0]),
            }
            | ({"workers": workers[row[0]]} if row[0] in workers else {})
        )
    return out


def _lease_states(con: sqlite3.Connection) -> dict[int, str]:
    """campaign id -> held / stale / released (nothing before schema revision 0002)."""
    has = con.execute(
        "SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'campaign_leases'"
    ).fetchone()
    if not has:
        return {}
    now = dt.datetime.now(dt.UTC).replace(tzinfo=None)
    states = {}
    for cid, host, pid, expires, released in con.execute(
        "SELECT campaign_id, host, pid, expires_at, released_at FROM campaign_leases "
        "WHERE scope = 'campaign'"
    ):
        gone = None if released is None else dt.datetime.fromisoformat(released)
        states[cid] = lease_state(host, pid, dt.datetime.fromisoformat(expires), gone, now)
    return states
