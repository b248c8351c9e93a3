"""What the user may name as the results database (``--db`` and the campaign's ``database:``).

A plain path is an SQLite file; anything with ``://`` is an SQLAlchemy URL. A URL that names
no file (``sqlite://``, ``sqlite:///``, ``sqlite:///:memory:``, or ``--db ""`` from an unset
shell variable) is an in-memory database: a campaign would run, report its trials and lose
every one of them when the process ends. Nothing tentacle does is useful without the rows
surviving the process, so such a URL is bad input, refused before anything runs.

PostgreSQL (several computers on one campaign, docs/multi-rig.md) is named
``postgresql+psycopg://user:password@host:port/database``: psycopg 3 is the driver tentacle
installs (the ``postgres`` extra). ``postgresql://`` and ``postgres://`` mean the same here
(SQLAlchemy would otherwise look for psycopg2); another PostgreSQL driver, or a URL that
names no database, is refused with the reason.
"""

from __future__ import annotations

from orchestrator.errors import UserInputError
from orchestrator.plain_text import check_name


def in_memory_reason(url: str) -> str | None:
    """Why ``url`` (an SQLAlchemy URL) stores nothing, or None when it names a real database."""
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError

    try:
        parsed = make_url(url)
    except ArgumentError:
        return None  # not a URL at all: the caller's own parsing says so
    if parsed.get_backend_name() != "sqlite":
        return None
    database = parsed.database or ""
    memory = (
        database in ("", ":memory:")
        or database.startswith("file::memory:")
        or parsed.query.get("mode") == "memory"
    )
    if not memory:
        return None
    return (
        f"{url!r} is an in-memory SQLite database: every trial would be lost when the run "
        "ends; name a file, e.g. 'sqlite:///results.db' or a plain path like results.db"
    )


PG_DRIVER = "postgresql+psycopg"
_PG_ALIASES = ("postgresql", "postgres")


def driver_url(url: str) -> str:
    """``url`` with the PostgreSQL driver tentacle uses made explicit (others unchanged)."""
    scheme, sep, rest = url.partition("://")
    if sep and scheme.lower() in _PG_ALIASES:
        return f"{PG_DRIVER}://{rest}"
    return url


def postgres_reason(url: str) -> str | None:
    """What is wrong with a PostgreSQL URL, or None (also for every other kind of URL)."""
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError

    try:
        parsed = make_url(driver_url(url))
    except ArgumentError:
        return None
    if parsed.get_backend_name() != "postgresql":
        return None
    shown = parsed.render_as_string(hide_password=True)
    if parsed.drivername != PG_DRIVER:
        return (
            f"{shown!r}: tentacle talks to PostgreSQL through psycopg 3; write "
            f"'{PG_DRIVER}://user@host:port/database'"
        )
    if not parsed.database:
        return (
            f"{shown!r} names no database; add it after the host, e.g. "
            f"'{PG_DRIVER}://user@host:5432/tentacle'"
        )
    return None


def cli_db_url(db: str, option: str = "--db") -> str:
    """The SQLAlchemy URL for a ``--db`` value; UserInputError for one that stores nothing."""
    if not db.strip():
        raise UserInputError(
            f"{option} {db!r}: empty (an unset shell variable?); name a database file, "
            "e.g. results.db"
        )
    check_name(db, option)
    url = db if "://" in db else f"sqlite:///{db}"
    reason = in_memory_reason(url) or postgres_reason(url)
    if reason is not None:
        raise UserInputError(f"{option} {reason}")
    return driver_url(url)
