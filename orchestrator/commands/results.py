"""`tentacle results ...`: list, show, trial, best, export, plot, rescore (and, in their own
modules, compare, rigs, and exclude/include/note/audit/import).

Listing commands print a rich table, or with ``--json`` exactly one JSON document on stdout.
Start-up stays light (no torch, pandas or matplotlib at import): ``results list`` only needs
SQLAlchemy. The database is ``results.db`` in the current folder unless ``--db`` names
another (an SQLAlchemy URL, or a plain file path taken as SQLite). The options and helpers
every results command shares (this one, compare, rigs) are in results_common.py.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from orchestrator.commands.figure_options import DpiOption, FormatOption, WidthOption
from orchestrator.commands.results_common import (
    DEFAULT_DB,
    DbOption,
    JsonOption,
    NameArg,
    campaign_in,
    db_url,
    emit_json,
    objective_direction,
    open_store,
    results_console,
    stored_config,
)
from orchestrator.errors import UserInputError
from orchestrator.trial_state import TrialStatus

app = typer.Typer(
    name="results",
    help="Query, export, plot and re-score the trials in the results database.",
    no_args_is_help=True,
)


def _fmt(value: Any, digits: int = 4) -> str:
    from orchestrator.console.number_format import num

    return num(value, digits)


def _deg(rad: float | None) -> str:
    from orchestrator.metric_registry import TIP_DEFLECTION

    return _fmt(TIP_DEFLECTION.to_display(rad), 4)


# ------------------------------------------------------------------------------ list


def _sqlite_file(db: str) -> Path | None:
    """The file behind a plain ``sqlite:///path`` URL (or a bare path), else None."""
    url = db_url(db)
    prefix = "sqlite:///"
    if not url.startswith(prefix) or "?" in url or url == prefix or url.endswith(":memory:"):
        return None
    return Path(url[len(prefix) :])


def _quick_list(db: str) -> list[dict[str, Any]] | None:
    """Campaign summaries via stdlib sqlite3 when the schema is at head; None: use the Store."""
    from orchestrator.store.quick import QuickReadError, list_campaigns
    from orchestrator.store.schema import HEAD_REVISION

    path = _sqlite_file(db)
    if path is None:
        return None
    try:
        import sqlite3

        if path.is_file():
            from urllib.parse import quote

            uri = f"file:{quote(str(path.resolve()))}?mode=ro"  # look, never write
            con = sqlite3.connect(uri, uri=True)
            try:
                rev = con.execute("SELECT version_num FROM alembic_version").fetchall()
            finally:
                con.close()
            if rev != [(HEAD_REVISION,)]:
                return None  # older (to upgrade) or newer (to refuse): the Store decides
        return list_campaigns(path)
    except sqlite3.Error:
        return None  # not ours or unreadable: let the Store say exactly what is wrong
    except QuickReadError as exc:
        raise UserInputError(f"--db {db}: {exc}") from None


@app.command("list")
def list_campaigns(db: DbOption = DEFAULT_DB, as_json: JsonOption = False) -> None:
    """List the campaigns in the database with their trial counts."""
    rows = _quick_list(db)
    if rows is None:
        from orchestrator.store.views import campaign_json

        store = open_store(db)
        try:
            rows = [
                campaign_json(s["campaign"], s["counts"], s["lease"])
                | ({"workers": s["workers"]} if s["workers"] else {})
                for s in store.campaign_summaries()
            ]
        finally:
            store.close()
    if as_json:
        # Plain JSON types only: no need for the numpy-aware encoder (keeps start-up light).
        sys.stdout.write(json.dumps({"database": db, "campaigns": rows}, indent=2) + "\n")
        return
    from orchestrator.console.table_fit import Column, print_table

    # The final outcomes a reader weighs a campaign by; the rest are in --json.
    counted = (TrialStatus.COMPLETED, TrialStatus.FAILED, TrialStatus.ABANDONED)
    columns = [
        Column("name", 0, "left"),
        Column("status", 0, "left"),
        Column("trials", 0),
        *(Column(str(s), 1) for s in counted),
        Column("created (UTC)", 2, "left"),
        Column("updated (UTC)", 3, "left"),
    ]
    cells = [
        [
            r["name"],
            r["status"],
            str(r["trials"]),
            *(str(r["trials_by_status"].get(s, 0)) for s in counted),
            (r["created_at"] or "")[:19],
            (r["updated_at"] or "")[:19],
        ]
        for r in rows
    ]
    print_table(results_console(), f"Campaigns in {db}", columns, cells, min_columns=3)
    from orchestrator.reports.tables import print_workers

    print_workers(results_console(), rows)  # several rigs on one campaign (docs/multi-rig.md)


# ------------------------------------------------------------------------------ show


@app.command("show")
def show(name: NameArg, db: DbOption = DEFAULT_DB, as_json: JsonOption = False) -> None:
    """Every trial of a campaign: setting, scores, truth (on the twin), times.

    Examples:

      tentacle results show dry-run
      tentacle results show dry-run --db sqlite:///tank.db --json
    """
    from orchestrator.store.views import UNITS, campaign_json, trial_json

    with campaign_in(name, db) as (store, record):
        trials = store.trials(record.id)
    counts: dict[str, int] = {}
    for t in trials:
        counts[t.status] = counts.get(t.status, 0) + 1
    if as_json:
        metric, direction = objective_direction(record)
        doc = campaign_json(record, counts)
        doc["objective"] = {"metric": metric, "direction": direction}
        emit_json({"campaign": doc, "units": UNITS, "trials": [trial_json(t) for t in trials]})
        return
    from orchestrator.reports.tables import print_trials

    print_trials(results_console(), record, trials, stored_config(record))


# ------------------------------------------------------------------------------ trial


@app.command("trial")
def trial(
    name: NameArg,
    index: Annotated[int, typer.Argument(help="Trial index (0-based, as `results show`).")],
    attempt: Annotated[
        int | None, typer.Option(help="Which attempt (default: the last one).")
    ] = None,
    db: DbOption = DEFAULT_DB,
    as_json: JsonOption = False,
) -> None:
    """One trial in full: proposal details, fault counts, stored arrays, rescores."""
    from orchestrator.store.views import UNITS, rescore_json, trial_detail_json

    with campaign_in(name, db) as (store, record):
        t = store.trial_by_index(record.id, index, attempt)
        if t is None:
            which = f" attempt {attempt}" if attempt is not None else ""
            raise UserInputError(f"campaign {name!r} has no trial {index}{which}")
        arrays = store.blobs(t.id)
        rescores = store.rescores(record.id, [t.id])
    doc = trial_detail_json(t)
    doc["arrays"] = {n: {"dtype": str(a.dtype), "shape": list(a.shape)} for n, a in arrays.items()}
    doc["rescores"] = [rescore_json(r) for r in rescores]
    if as_json:
        emit_json({"campaign": name, "units": UNITS, "trial": doc})
        return
    from rich.table import Table

    table = Table(title=f"{name}: trial {t.index} (attempt {t.attempt})", show_header=False)
    table.add_column("field")
    table.add_column("value")
    from orchestrator.reports.tables import objective_metric, trial_fields

    objective = objective_metric(stored_config(record))
    for label, value in trial_fields(doc, UNITS, objective):
        table.add_row(label, value)
    for key, value in doc["faults"].items():
        table.add_row(f"faults.{key}", _fmt(value))
    for key, spec in doc["arrays"].items():
        table.add_row(f"array {key}", f"{spec['dtype']} {tuple(spec['shape'])}")
    for r in doc["rescores"]:
        table.add_row(
            f"rescore {r['estimator_hash'][:12]}", f"twi={_fmt(r['twi'])} ({r['estimator']})"
        )
    results_console().print(table)


# ------------------------------------------------------------------------------ best


from orchestrator.commands.results_best import best  # noqa: E402  (its own module)

app.command("best")(best)


# ------------------------------------------------------------------------------ export


@app.command("export")
def export(
    name: NameArg,
    out: Annotated[
        str,
        typer.Option(
            "--out",
            help="File to write (.csv, .json, .parquet), or - for stdout.",
            metavar="FILE",
        ),
    ],
    fmt: Annotated[
        str | None,
        typer.Option(
            "--format",
            help="csv, json or parquet (default: the --out suffix's; csv on stdout).",
            case_sensitive=False,
            metavar="FORMAT",
        ),
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing file.")] = False,
    db: DbOption = DEFAULT_DB,
) -> None:
    """Write a campaign's trials as CSV, JSON (records) or Parquet, one row per trial.

    The format follows the suffix of --out. An existing file is kept unless --force; the
    file is written whole or not at all, and the results database is never a target.

    Examples:

      tentacle results export dry-run --out trials.parquet
      tentacle results export dry-run --out - --format json | jq length
    """
    from orchestrator import api
    from orchestrator.reports.export import STDOUT, check_target, export_format, sqlite_files

    check_target(out, force=force, protected=sqlite_files(db_url(db)))  # before reading
    fmt = export_format(out, fmt)
    n = api.export_trials(name, out, fmt, db=db, force=force)
    where = "stdout" if out == STDOUT else out
    print(f"wrote {n} trials of {name!r} to {where} ({fmt})", file=sys.stderr)


# ------------------------------------------------------------------------------ plot


@app.command("plot")
def plot(
    name: NameArg,
    out: Annotated[Path, typer.Option("--out", help="Folder for the figures (created).")],
    trial_index: Annotated[
        int | None,
        typer.Option("--trial", help="Trial for the pressure/shape figure (default: the best)."),
    ] = None,
    fmt: FormatOption = None,
    dpi: DpiOption = None,
    width: WidthOption = None,
    db: DbOption = DEFAULT_DB,
) -> None:
    """Fig. 5 of the paper, the GP posterior with the trials, and one trial's traces/shapes.

    Examples:

      tentacle results plot dry-run --out figs
      tentacle results plot dry-run --out figs --format pdf --width single
    """
    from orchestrator.console import terminal
    from orchestrator.reports import files as report_files
    from orchestrator.reports.figure_style import figure_options

    options = figure_options(fmt, dpi, width)
    if out.exists() and not out.is_dir():
        raise UserInputError(f"--out {out}: exists and is not a folder")
    with campaign_in(name, db) as (store, record):
        written = report_files.write_all(
            store, record, out, trial_index, options, warn=terminal.warning
        )
    for path in written:
        print(f"wrote {path}", file=sys.stderr)


# ------------------------------------------------------------------------------ rescore


@app.command("rescore")
def rescore(
    name: NameArg,
    estimator: Annotated[
        str | None,
        typer.Option(
            "--estimator",
            help="Checkpoint file, or a shipped estimator name (default: the campaign's own).",
        ),
    ] = None,
    twi_field: Annotated[
        str | None,
        typer.Option(help="TWI of: displacement, angle or curvature (default: the campaign's)."),
    ] = None,
    twi_frame: Annotated[
        str | None, typer.Option(help="TWI in the lab or root frame (default: the campaign's).")
    ] = None,
    db: DbOption = DEFAULT_DB,
    as_json: JsonOption = False,
) -> None:
    """Re-estimate every stored recording and re-score it; originals are kept.

    The TWI is taken under the campaign's definition (a campaign stored before files named
    one: the project's current definition), or under --twi-field/--twi-frame.
    """
    from orchestrator import api
    from orchestrator.console import terminal

    with campaign_in(name, db, readonly=False) as (store, record):
        summary = api.rescore_campaign(
            store, record, estimator, twi_field=twi_field, twi_frame=twi_frame
        )
    for damaged in summary["damaged"]:
        terminal.warning(f"{damaged['error']}; not re-scored")
    if as_json:
        emit_json(summary)
        return
    from orchestrator.console.table_fit import Column, print_table

    columns = [
        Column("#", 0),
        Column("TWI (orig)", 0),
        Column("TWI (new)", 0),
        Column("tip (deg, orig)", 1),
        Column("tip (deg, new)", 1),
    ]
    cells = [
        [
            str(r["index"]),
            _fmt(r["original"]["twi"], 3),
            _fmt(r["rescored"]["twi"], 3),
            _deg(r["original"]["tip_deflection_rad"]),
            _deg(r["rescored"]["tip_deflection_rad"]),
        ]
        for r in summary["trials"]
    ]
    title = (
        f"{name} re-scored with {summary['estimator']} "
        f"(TWI of the {summary['twi_frame']}-frame {summary['twi_field']})"
    )
    print_table(results_console(), title, columns, cells, min_columns=3)
    if summary["skipped"]:
        print(f"skipped {len(summary['skipped'])} trials without a recording", file=sys.stderr)


# ------------------------------------------------------------------------------ compare

from orchestrator.commands.results_compare import compare  # noqa: E402  (its own module)

app.command("compare")(compare)

# ------------------------------------------------------------------------------ rigs

from orchestrator.commands.results_rigs import rigs  # noqa: E402  (its own module)

app.command("rigs")(rigs)

# ------------------------------------------------------------------------------ pareto

from orchestrator.commands.results_pareto import pareto  # noqa: E402  (its own module)

app.command("pareto")(pareto)

# ------------------------------------------------------------------------------ audit

from orchestrator.commands import results_audit  # noqa: E402  (its own module)

app.command("exclude")(results_audit.exclude)
app.command("include")(results_audit.include)
app.command("note")(results_audit.note)
app.command("audit")(results_audit.audit)
app.command("import")(results_audit.import_file)
