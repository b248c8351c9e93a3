"""``tentacle results compare A B ...``: campaigns side by side (orchestrator.reports.compare)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from orchestrator.commands.figure_options import DpiOption, FormatOption, WidthOption
from orchestrator.errors import UserInputError


def compare(
    campaigns: Annotated[
        list[str],
        typer.Argument(
            help="Campaigns: NAME (in --db) or DB:NAME (a file or URL, then the name).",
            metavar="CAMPAIGN...",
        ),
    ],
    db: Annotated[
        str,
        typer.Option(
            "--db",
            help="Database of the campaigns named without DB: (default ./results.db).",
            metavar="URL",
        ),
    ] = "sqlite:///results.db",
    tolerance: Annotated[
        float, typer.Option(help="'Within' means within this fraction of the reference.")
    ] = 0.02,
    optimum: Annotated[
        float | None,
        typer.Option(
            help="The true optimum, in the objective's display unit (deg for a tip "
            "deflection), instead of computing the twin's.",
        ),
    ] = None,
    twin: Annotated[
        bool,
        typer.Option(
            "--twin/--no-twin",
            help="Compute the twin's true optimum for the regret (a minute or two).",
        ),
    ] = True,
    plot: Annotated[
        Path | None, typer.Option(help="Draw the comparison to a .png, .pdf or .svg file.")
    ] = None,
    fmt: FormatOption = None,
    dpi: DpiOption = None,
    width: WidthOption = None,
    as_json: Annotated[
        bool, typer.Option("--json", help="Print one JSON document on stdout.")
    ] = False,
) -> None:
    """Compare campaigns: best so far, regret on the twin, best settings, trials to within 2%.

    Examples:

      tentacle results compare dry-ei dry-ucb
      tentacle results compare a.db:tank b.db:tank --plot compare.pdf --width single
    """
    from orchestrator.reports import compare as cmp

    if len(campaigns) < 2:
        raise UserInputError("compare: name at least two campaigns")
    if not (0.0 < tolerance < 1.0):
        raise UserInputError(f"--tolerance: expected a fraction in (0, 1), got {tolerance:g}")
    options = _plot_options(plot, fmt, dpi, width)
    runs = [_load(spec, db) for spec in campaigns]
    cmp.objective_of(runs)  # refuses mixed objectives before minutes of twin runs
    reference = _reference_optimum(runs, optimum, twin)
    if twin:  # the twin's prediction of each trial (the prior's twin, or the rig's)
        from orchestrator.reports.twin_prediction import predictions, twin_source

        for r in runs:
            r.twin = twin_source(r.config)
            r.predictions = predictions(r.config, r.trials)
    doc = cmp.comparison(runs, tolerance, reference)
    if plot is not None and options is not None:
        from orchestrator.reports.compare_figure import plot_comparison

        plot_comparison(doc, runs, plot, options)
        print(f"wrote {plot}", file=sys.stderr)
    if as_json:
        from orchestrator.commands.results_common import emit_json

        emit_json(doc)
        return
    _print(doc)


def _plot_options(plot: Path | None, fmt: str | None, dpi: float | None, width: str | None) -> Any:
    """The figure options of ``--plot``, checked before any campaign is read (None: no plot)."""
    if plot is None:
        return None
    from orchestrator.reports.figure_style import figure_options, format_of_path

    options = figure_options(format_of_path(plot, fmt), dpi, width)
    if not plot.parent.exists():
        raise UserInputError(f"--plot {plot}: folder {plot.parent} does not exist")
    return options


def _reference_optimum(runs: list[Any], optimum: float | None, twin: bool) -> float | None:
    """The given optimum in SI, or None; with --twin the runs get the twin's own optima."""
    from orchestrator.reports import compare as cmp

    if optimum is not None:
        from orchestrator.metric_registry import metric as registry_metric

        metric, _direction = cmp.objective_of(runs)
        return optimum / registry_metric(metric).display_scale  # display unit -> SI
    if twin and all(r.trials and any(t.has_truth for t in r.trials) for r in runs):
        _twin_optima(runs)
    return None


def _load(spec: str, default_db: str) -> Any:
    """One campaign of the comparison, read whole (the store is closed afterwards)."""
    from orchestrator.commands.results_common import campaign_in, stored_config
    from orchestrator.reports.compare import Compared, parse_spec

    where, name = parse_spec(spec, default_db)
    with campaign_in(name, where) as (store, record):
        trials = store.trials(record.id)
    config = stored_config(record)
    if config is None:
        raise UserInputError(f"{spec}: the stored campaign file no longer validates")
    return Compared(spec, where, record, trials, config)


def _twin_optima(runs: list[Any]) -> None:
    """Each campaign's twin optimum, computed once per preset and space (minutes of
    simulation): a counting progress bar on a terminal, else one line on stderr each."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    from orchestrator.console.terminal import stderr_console
    from orchestrator.reports.compare import TwinOptima, optimum_points, twin_preset

    optima = TwinOptima()
    console = stderr_console()
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn())
    with Progress(*columns, console=console, transient=True) as progress:
        for r in runs:
            if optima.known(r.config):
                r.optimum = optima.optimum(r.config)
                continue
            total = optimum_points(r.config)
            what = f"twin optimum ({twin_preset(r.config)})"
            if not console.is_terminal:  # a log or a pipe: no bar is drawn there
                console.print(f"computing the {what}: up to {total} twin simulations")
            task = progress.add_task(what, total=total)
            r.optimum = optima.optimum(r.config, lambda t=task: progress.advance(t))
            progress.update(task, completed=total)  # the search may stop short of its bar


def _print(doc: dict[str, Any]) -> None:
    """The comparison as a table that fits the terminal, in display units."""
    from orchestrator.commands.results_common import results_console
    from orchestrator.console.number_format import num
    from orchestrator.console.table_fit import Column, print_table
    from orchestrator.metric_registry import AMPLITUDE
    from orchestrator.metric_registry import metric as registry_metric

    m = registry_metric(doc["objective"]["metric"])
    pct = f"{num(doc['tolerance'] * 100, 2)}%"
    columns = [
        Column("campaign", 0, "left"),
        Column("acq.", 3, "left"),
        Column("trials", 2),
        Column(f"best {m.header}", 0),
        Column("at #", 1),
        Column("f (Hz)", 0),
        Column("f/f0", 2),
        Column("A (deg)", 0),
        Column(f"trials to within {pct}", 0),
        Column(f"optimum {m.header}", 4),
        Column(f"final regret{' (' + m.display_unit + ')' if m.display_unit else ''}", 3),
        Column("measured - twin (mean)", 4),
    ]
    rows = []
    for c in doc["campaigns"]:
        b = c["best"] or {}
        last = c["trials"][-1]["regret"] if c["trials"] else None
        amp = b.get("amplitude_rad")
        rows.append(
            [
                c["label"],
                c["acquisition"],
                str(c["completed_trials"]),
                num(m.to_display(b.get("objective"))),
                str(b.get("index", "-")),
                num(b.get("frequency_hz")),
                num(b.get("ratio"), 3),
                num(AMPLITUDE.to_display(amp), 3),
                "-" if c["trials_to_within"] is None else str(c["trials_to_within"]),
                num(m.to_display((c["optimum"] or {}).get("objective"))),
                num(m.to_display(last), 3),
                num(m.to_display(c["twin_mean_difference"]), 3),
            ]
        )
    title = f"{doc['objective']['direction']} {m.label}: within {pct} of {doc['reference']}"
    print_table(results_console(), title, columns, rows)
