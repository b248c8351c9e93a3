"""`tentacle results exclude/include/note/audit/import`: changes to a campaign's data, each
one a row of its audit log (when, who: the OS user and host, what, why).

An excluded trial keeps its rows and data and its slot (it is not re-run) but leaves the
model and ``best`` from the next proposal on; ``include`` undoes it. ``import`` enters earlier
trials from a file ``results export`` wrote as observations of their own slots. Each change
is one transaction: refused (exit 2, the reason named) or written whole.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from orchestrator.commands.results_common import (
    DEFAULT_DB,
    DbOption,
    JsonOption,
    NameArg,
    campaign_in,
    emit_json,
    results_console,
    stored_config,
)
from orchestrator.errors import UserInputError

TrialArg = Annotated[int, typer.Argument(help="Trial index (as `results show`).", metavar="TRIAL")]
ReasonOption = Annotated[
    str, typer.Option("--reason", help="Why (kept in the audit log).", metavar="TEXT")
]


def _said(entry: Any, what: str) -> None:
    from orchestrator.console import terminal

    terminal.say(f"{what} (audit #{entry.id}, {entry.user}@{entry.host})")


def exclude(
    name: NameArg, trial: TrialArg, reason: ReasonOption, db: DbOption = DEFAULT_DB
) -> None:
    """Leave a completed trial out of the model and `best` (its data are kept).

    Examples:

      tentacle results exclude dry-run 3 --reason "bubble on sensor p2"
    """
    with campaign_in(name, db, readonly=False) as (store, record):
        entry = store.exclude_trial(record.id, trial, reason)
    _said(entry, f"{name}: trial {trial} excluded from the next proposal on")


def include(
    name: NameArg, trial: TrialArg, reason: ReasonOption = "", db: DbOption = DEFAULT_DB
) -> None:
    """Undo an exclusion: the trial is an observation again from the next proposal on."""
    with campaign_in(name, db, readonly=False) as (store, record):
        entry = store.include_trial(record.id, trial, reason)
    _said(entry, f"{name}: trial {trial} included again")


def note(
    name: NameArg,
    trial: TrialArg,
    text: Annotated[str, typer.Argument(help="The note.", metavar="TEXT")],
    db: DbOption = DEFAULT_DB,
) -> None:
    """A note on a trial, shown by `results show` and the dashboard."""
    with campaign_in(name, db, readonly=False) as (store, record):
        entry = store.note_trial(record.id, trial, text)
    _said(entry, f"{name}: note added to trial {trial}")


def audit(name: NameArg, db: DbOption = DEFAULT_DB, as_json: JsonOption = False) -> None:
    """Every recorded change to a campaign's data: when (UTC), who, what, why."""
    from orchestrator.store.views import iso

    with campaign_in(name, db) as (store, record):
        log = store.audit_log(record.id)
    rows = [
        {
            "id": e.id,
            "at": iso(e.at),
            "user": e.user,
            "host": e.host,
            "action": e.action,
            "trial_index": e.trial_index,
            "detail": e.detail,
        }
        for e in log
    ]
    if as_json:
        emit_json({"campaign": name, "timestamps": "UTC, ISO 8601", "audit": rows})
        return
    from orchestrator.console.table_fit import Column, print_table

    columns = [
        Column("#", 3),
        Column("when (UTC)", 0, "left"),
        Column("who", 2, "left"),
        Column("action", 0, "left"),
        Column("trial", 0),
        Column("detail", 1, "left"),
    ]
    cells = [
        [
            str(r["id"]),
            str(r["at"])[:19],
            f"{r['user']}@{r['host']}",
            str(r["action"]),
            "-" if r["trial_index"] is None else str(r["trial_index"]),
            str(r["detail"]) or "-",
        ]
        for r in rows
    ]
    print_table(results_console(), f"{name}: audit log", columns, cells, min_columns=3)


def import_file(
    name: NameArg,
    file: Annotated[Path, typer.Argument(help="A .csv or .parquet `results export` wrote.")],
    db: DbOption = DEFAULT_DB,
    as_json: JsonOption = False,
) -> None:
    """Enter earlier trials (setting and scores) as imported observations.

    The file's columns and units must be those `results export` writes, and every
    completed row's setting must lie in this campaign's space; rows not completed or
    excluded are skipped. The whole file is imported, or nothing.

    Examples:

      tentacle results import dry-run earlier.csv
    """
    from orchestrator.campaign.imported import read_checked

    with campaign_in(name, db, readonly=False) as (store, record):
        config = stored_config(record)
        if config is None:
            raise UserInputError(f"campaign {name!r}: its stored file no longer validates")
        checked = read_checked(file, config)
        indices = store.import_trials(record.id, checked.source, checked.trials)
    skipped = {str(k): v for k, v in checked.skipped.items()}
    if as_json:
        emit_json(
            {
                "campaign": name,
                "file": checked.source.file,
                "sha256": checked.source.sha256,
                "imported": [
                    {"index": i, "row": t.row} for i, t in zip(indices, checked.trials, strict=True)
                ],
                "skipped_rows": skipped,
            }
        )
        return
    left = f"; skipped {len(skipped)} rows (not completed, or excluded)" if skipped else ""
    print(
        f"imported {len(indices)} trials of {file} into {name!r} as trials {indices[0]} to "
        f"{indices[-1]}{left}",
        file=sys.stderr,
    )
