"""A results database on a server (PostgreSQL): its engine, and its errors in plain words.

SQLite's particulars (WAL, ``BEGIN IMMEDIATE``, read-only file URIs) live in store.py; a
server needs none of them: it has row locks (``SELECT ... FOR UPDATE``) and MVCC, so a
reader never blocks a writer. What it adds is the network: a driver error such as
"connection refused" or "password authentication failed" names neither the URL nor a way
out, so ``explain_server_error`` adds both.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from sqlalchemy import create_engine

if TYPE_CHECKING:
    from sqlalchemy import Engine
    from sqlalchemy.engine import URL

CONNECT_TIMEOUT_S = 10  # a server that does not answer is reported, not waited on forever


def server_engine(url: URL, *, readonly: bool) -> Engine:
    """An engine on a database server; ``readonly`` sessions cannot write (the server
    itself refuses: ``default_transaction_read_only``)."""
    args: dict[str, object] = {"connect_timeout": CONNECT_TIMEOUT_S}
    if readonly:
        args["options"] = "-c default_transaction_read_only=on"
    # pre_ping: a pooled connection the server closed (restart, idle timeout) is replaced
    # instead of failing the next trial's write.
    return create_engine(url, connect_args=args, pool_pre_ping=True)


_HINTS: tuple[tuple[tuple[str, ...], str], ...] = (
    (
        ("connection refused", "could not connect", "no route to host", "timeout expired"),
        "no PostgreSQL server answers at that host and port; start it, or check the host, "
        "the port and the firewall",
    ),
    (
        ("password authentication failed", "no password supplied", "authentication failed"),
        "the server refused the user name or password; put the right ones in the URL "
        "(user:password@host) or in ~/.pgpass",
    ),
    (
        ("does not exist",),
        "create it first (e.g. `createdb -h HOST -U USER tentacle`), or name an existing "
        "database in the URL",
    ),
    (
        ("permission denied",),
        "this user may not create or change tables there; ask the database's owner to "
        "`GRANT CREATE ON SCHEMA public` to it, or use the owner's account",
    ),
    (
        ("read-only transaction",),
        "this command opened the database read-only and something tried to write",
    ),
)


def explain_server_error(doing: str, shown: str, orig: object) -> str:
    """``doing`` is e.g. "cannot open"; ``shown`` the URL without its password."""
    cause = " ".join(str(orig).split())  # libpq's messages run over several lines
    head = f"{doing} {shown} failed: {cause}"
    low = cause.lower()
    for keys, hint in _HINTS:
        if any(k in low for k in keys):
            return f"{head}: {hint}"
    return head
