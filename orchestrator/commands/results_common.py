"""What every ``tentacle results`` command shares: the ``--db``/``--json``/name options,
opening the database and finding a campaign (user errors exit 2), the JSON and table
outputs, and a stored campaign's config and objective.

The subcommands (results.py, results_best.py, results_compare.py, results_rigs.py) import
it; it imports none of them. Light at import (typer only), like the commands.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Annotated, Any

import typer

from orchestrator.errors import UserInputError

DEFAULT_DB = "sqlite:///results.db"
DbOption = Annotated[
    str,
    typer.Option(
        "--db",
        help="Results database: an SQLAlchemy URL or a file path (default: ./results.db).",
        metavar="URL",
    ),
]
JsonOption = Annotated[bool, typer.Option("--json", help="Print one JSON document on stdout.")]
NameArg = Annotated[str, typer.Argument(help="Campaign name.")]


def db_url(db: str) -> str:
    """A plain path means an SQLite file; anything with ``://`` is an SQLAlchemy URL.

    An empty value or an in-memory database is refused (UserInputError): it stores nothing.
    """
    from orchestrator.database_url import cli_db_url

    return cli_db_url(db)


def open_store(db: str, *, readonly: bool = True) -> Any:
    """Open an existing results database (read-only unless asked); bad paths exit 2."""
    from orchestrator.store import Store, StoreError

    try:
        return Store.open(db_url(db), create=False, readonly=readonly)
    except StoreError as exc:
        raise UserInputError(f"--db {shown_db(db)}: {exc}") from None


def shown_db(db: str) -> str:
    """The --db value fit for a message: a URL's password masked."""
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError

    try:
        return make_url(db_url(db)).render_as_string(hide_password=True) if "://" in db else db
    except ArgumentError:
        return db


@contextmanager
def campaign_in(name: str, db: str, *, readonly: bool = True) -> Iterator[tuple[Any, Any]]:
    """The store (closed afterwards) and the named campaign's record; user errors exit 2."""
    store = open_store(db, readonly=readonly)
    try:
        yield store, find_campaign(store, name, db)
    finally:
        store.close()


def find_campaign(store: Any, name: str, db: str) -> Any:
    record = store.get_campaign(name)
    if record is None:
        import difflib

        known = [c.name for c in store.list_campaigns()]
        hint = difflib.get_close_matches(name, known, n=1)
        more = f"; did you mean {hint[0]!r}?" if hint else ""
        listing = f" (it holds: {', '.join(known)})" if known else " (it holds no campaigns)"
        raise UserInputError(f"no campaign named {name!r} in {db}{more}{listing}")
    return record


def emit_json(document: Any) -> None:
    from orchestrator.store.blobs import jsonable

    sys.stdout.write(json.dumps(jsonable(document), indent=2, allow_nan=False) + "\n")


def results_console() -> Any:
    from orchestrator.console.terminal import table_console

    return table_console()  # piped: 200 columns; user text literal (no markup)


def stored_config(record: Any) -> Any:
    """The stored campaign's config (None if its YAML no longer validates)."""
    from orchestrator.config import config_from_stored

    try:
        return config_from_stored(record.yaml_text, f"campaign {record.name!r} (stored)")
    except UserInputError:
        return None


def objective_direction(record: Any) -> tuple[str, str]:
    """(metric, direction) of a stored campaign; its YAML was valid when it was stored."""
    cfg = stored_config(record)
    if cfg is None:
        return "objective", "maximize"
    return cfg.objective.metric, cfg.objective.direction
