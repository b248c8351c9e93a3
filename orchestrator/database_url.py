"""What the user may name as the results database (``--db`` and the campaign's ``database:``).

A plain path is an SQLite file; anything with ``://`` is an SQLAlchemy URL. A URL whose
database SQLite keeps in no file (``sqlite://``, ``sqlite:///:memory:``,
``sqlite:///file:m?mode=memory&uri=true``, ... or ``--db ""`` from an unset shell variable)
is an in-memory database: a campaign would run, report its trials and lose every one of them
when the process ends. Nothing tentacle does is useful without the rows surviving the
process, so such a URL is bad input, refused before anything runs. Which URLs those are is
SQLite's answer after connecting (``PRAGMA database_list``), not a list of spellings.

PostgreSQL (several computers on one campaign, docs/multi-rig.md) is named
``postgresql+psycopg://user:password@host:port/database``: psycopg 3 is the driver tentacle
installs (the ``postgres`` extra). ``postgresql://`` and ``postgres://`` mean the same here
(SQLAlchemy would otherwise look for psycopg2); another PostgreSQL driver, or a URL that
names no database, is refused with the reason.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple
from urllib.parse import quote, unquote, urlsplit

from orchestrator.errors import UserInputError
from orchestrator.plain_text import check_name

if TYPE_CHECKING:
    from sqlalchemy.engine import URL


def in_memory_reason(url: str) -> str | None:
    """Why ``url`` (an SQLAlchemy URL) stores nothing, or None when it names a real database.

    SQLite itself is asked, not the URL's spelling: an SQLite URL has many ways to say "in
    memory" (``:memory:``, ``file::memory:``, ``mode=memory``, ``vfs=memdb``, an empty
    name for a temporary file). After connecting, ``PRAGMA database_list`` names the file
    behind the main database; only a file that is there on disk keeps the trials.
    """
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError

    try:
        parsed = make_url(url)
    except ArgumentError:
        return None  # not a URL at all: the caller's own parsing says so
    if parsed.get_backend_name() != "sqlite":
        return None
    storage = sqlite_storage(parsed)
    if storage is None or storage.on_disk:
        return None  # a file on disk (or no answer: opening the store reports why)
    main_file = storage.main_file
    where = "in memory" if not main_file else f"in SQLite's {main_file!r}, not a file"
    return (
        f"{url!r} is an in-memory SQLite database (SQLite keeps it {where}): every trial "
        "would be lost when the run ends; name a file, e.g. 'sqlite:///results.db' or a "
        "plain path like results.db"
    )


class SqliteStorage(NamedTuple):
    main_file: str  # SQLite's name for it: '' in memory or a temporary file
    on_disk: bool  # whether that name is a file on disk, so the rows outlive the process


def sqlite_storage(url: URL) -> SqliteStorage | None:
    """Where SQLite keeps ``url``'s main database; None when SQLite cannot open it as it
    is (a file not created yet, a missing folder: opening the store says which).

    Asking creates nothing: the look opens the database with ``mode=rw`` put before the
    URL's own parameters (so its ``mode=memory`` still wins), which opens an existing file
    or a memory database but never creates a file. Several workers starting at once on a
    new file are so never raced by a look that made, then removed, their file.
    """
    from sqlalchemy.exc import SQLAlchemyError

    try:
        # The dialect alone parses the URL; an engine would pick a pool (and warn about
        # ``mode=memory``) for a connection this look never makes through it.
        args, kwargs = url.get_dialect()().create_connect_args(url)
    except (SQLAlchemyError, ImportError):
        return None  # no such driver: opening the store says so, with the URL
    name = str(args[0]) if args else ""
    uri = name if kwargs.get("uri") else f"file:{quote(name)}"
    base, _, query = uri.partition("?")
    main_file = _main_file(f"{base}?mode=rw" + (f"&{query}" if query else ""))
    if main_file is None and _creates_nothing(uri):
        main_file = _main_file(uri)  # its own mode (e.g. rwc) refused ours: ask as it is
    if main_file is None:
        return None
    return SqliteStorage(main_file, bool(main_file) and Path(main_file).is_file())


def _main_file(uri: str) -> str | None:
    """SQLite's ``PRAGMA database_list`` name of the main database at ``uri``, or None."""
    import sqlite3

    try:
        conn = sqlite3.connect(uri, uri=True, timeout=1.0)
    except sqlite3.Error:
        return None
    try:
        rows = conn.execute("PRAGMA database_list").fetchall()
    except sqlite3.Error:
        return None
    finally:
        conn.close()
    return next(str(row[2]) for row in rows if row[1] == "main")


def _creates_nothing(uri: str) -> bool:
    """Whether opening ``uri`` as it is can create no file: its path is empty (SQLite's
    temporary database) or names a file that is there already."""
    path = unquote(urlsplit(uri).path)
    return not path or Path(path).exists()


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
