"""Schema versioning: alembic revisions, upgrade to head, and refusing a newer database.

The database records its alembic revision in ``alembic_version``. Reading that one row is
cheap, so ``tentacle results ...`` checks it against ``KNOWN_REVISIONS`` without importing
alembic; alembic is imported only when a database actually needs creating or upgrading.
A revision the code does not know was written by newer software: it is refused, since this
code cannot know what the newer columns mean.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from collections.abc import Sequence

    from sqlalchemy import Connection

MIGRATIONS_DIR = Path(__file__).resolve().parent.parent / "migrations"
# Every revision this code knows, oldest first; the last is the head. A test checks this
# list against the alembic scripts so the two cannot drift apart.
KNOWN_REVISIONS: tuple[str, ...] = (
    "0001_initial",
    "0002_campaign_lease",
    "0003_trial_leases_multi_worker",
    "0004_audit_log",
    "0005_researcher_queue_approvals",
    "0006_trial_swim_speed",
)
HEAD_REVISION = KNOWN_REVISIONS[-1]
LEASE_REVISION = "0002_campaign_lease"  # campaign_leases and campaign_provenance from here on
WORKERS_REVISION = "0003_trial_leases_multi_worker"  # campaign_workers and trial_leases
AUDIT_REVISION = "0004_audit_log"  # audit_log: exclusions, notes, imports
RESEARCHER_REVISION = "0005_researcher_queue_approvals"  # queued_settings, trial_approvals
SWIM_REVISION = "0006_trial_swim_speed"  # trials.swim_speed_m_s


def reached(revision: str | None, target: str) -> bool:
    """Whether a database at ``revision`` has the tables ``target`` added."""
    if revision is None or revision not in KNOWN_REVISIONS:
        return False
    return KNOWN_REVISIONS.index(revision) >= KNOWN_REVISIONS.index(target)


class SchemaTooNew(Exception):
    """The database was written by a newer version of the software."""


def current_revision(conn: Connection) -> str | None:
    """The database's alembic revision, or None for a database without our tables."""
    from sqlalchemy import inspect, text

    if not inspect(conn).has_table("alembic_version"):
        return None
    rows: Sequence[str] = (
        conn.execute(text("SELECT version_num FROM alembic_version")).scalars().all()
    )
    if len(rows) > 1:
        raise SchemaTooNew(f"database has several schema heads {rows}; this code knows one")
    return rows[0] if rows else None


def check_revision(revision: str | None) -> None:
    """Raise SchemaTooNew for a revision this code does not know."""
    if revision is not None and revision not in KNOWN_REVISIONS:
        # Kept free of SQLAlchemy: orchestrator.store.quick calls this too.
        raise SchemaTooNew(
            f"the database's schema revision {revision!r} is newer than this software "
            f"(which knows up to {HEAD_REVISION!r}); upgrade tentacle to read it"
        )


def _alembic_config(conn: Connection) -> object:
    from alembic.config import Config

    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    cfg.attributes["connection"] = conn
    return cfg


# Any fixed 64-bit number: the advisory lock all tentacle processes take to change a schema.
PG_SCHEMA_LOCK = 7_264_117_018


def upgrade_to_head(conn: Connection) -> None:
    """Create or upgrade the schema on ``conn`` (alembic upgrade head), in its transaction.

    On PostgreSQL several workers may open a new database at the same moment: a transaction
    advisory lock lets one create the tables while the others wait, then find them at head
    (SQLite's ``BEGIN IMMEDIATE`` already serialises the writers).
    """
    from alembic import command
    from sqlalchemy import text

    if conn.dialect.name == "postgresql":
        conn.execute(text("SELECT pg_advisory_xact_lock(:key)"), {"key": PG_SCHEMA_LOCK})
        if current_revision(conn) == HEAD_REVISION:
            return

    command.upgrade(_alembic_config(conn), "head")  # type: ignore[arg-type]


def script_revisions() -> list[str]:
    """The revisions of the alembic scripts, oldest first (used by the consistency test)."""
    from alembic.script import ScriptDirectory

    script = ScriptDirectory(str(MIGRATIONS_DIR))
    return [rev.revision for rev in reversed(list(script.walk_revisions()))]
