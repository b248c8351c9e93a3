"""What went wrong with a database, in words a user can act on.

A driver error alone ("database disk image is malformed", "attempt to write a readonly
database") names neither the file nor a way out. For SQLite this adds both: for a damaged
file the result of ``PRAGMA integrity_check`` (run on a read-only connection, so the look
changes nothing), for a read-only one the path that cannot be written.
"""

from __future__ import annotations

import os
import sqlite3
from pathlib import Path
from urllib.parse import quote

_CORRUPT = ("malformed", "not a database", "corrupt", "file is encrypted")
_READONLY = ("readonly database", "read-only", "attempt to write a readonly")
_LOCKED = ("database is locked", "database table is locked")
_FULL = ("disk i/o error", "database or disk is full", "disk full")


def integrity_report(path: Path, limit: int = 5) -> str:
    """The first lines of ``PRAGMA integrity_check`` on a read-only connection."""
    try:
        con = sqlite3.connect(f"file:{quote(str(path.resolve()))}?mode=ro", uri=True, timeout=5)
        try:
            lines = [str(r[0]) for r in con.execute(f"PRAGMA integrity_check({int(limit)})")]
        finally:
            con.close()
    except sqlite3.Error as exc:
        return f"the check itself failed: {exc}"
    return "; ".join(lines) or "no result"


def readonly_culprit(path: Path) -> str | None:
    """Which of the file, its folder (for the -wal and -shm files) this process cannot
    write; None when both can be written."""
    if path.exists() and not os.access(path, os.W_OK):
        return f"the file {path} is read-only"
    folder = path.resolve().parent
    if not os.access(folder, os.W_OK):
        return f"the folder {folder} is read-only (SQLite writes {path.name}-wal beside it)"
    return None


def readonly_message(shown: str, culprit: str) -> str:
    return (
        f"cannot write to {shown}: {culprit}; make it writable, or copy the database "
        "somewhere writable and name the copy with --db"
    )


def explain_database_error(doing: str, shown: str, path: Path | None, orig: object) -> str:
    """``doing`` is e.g. "read from"; ``shown`` the database as the user named it."""
    cause = str(orig)
    low = cause.lower()
    head = f"{doing} {shown} failed: {cause}"
    if path is None:
        return head
    if any(k in low for k in _CORRUPT):
        return (
            f"{head}. The file {path} is damaged: PRAGMA integrity_check says: "
            f"{integrity_report(path)}. Restore it from a backup, or salvage what is left "
            f"with `sqlite3 {path} .recover | sqlite3 recovered.db`"
        )
    if any(k in low for k in _READONLY):
        culprit = readonly_culprit(path) or f"the file {path} is read-only to this process"
        return f"{head}: " + readonly_message(shown, culprit)
    if any(k in low for k in _LOCKED):
        return (
            f"{head}: another process held the database's write lock for longer than the "
            "busy timeout; find it (e.g. `fuser` on the file) and try again"
        )
    if any(k in low for k in _FULL):
        return (
            f"{head}: the disk (or this process's file-size limit, `ulimit -f`) is full; "
            "free space, then resume the campaign"
        )
    return head
