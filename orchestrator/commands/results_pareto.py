"""``tentacle results pareto CAMPAIGN``: the campaign's Pareto set and its hypervolume.

The document is orchestrator/reports/pareto.py's (SI in ``--json``); the table shows each
objective in its display unit. Loads torch (BoTorch's hypervolume utilities).
"""

from __future__ import annotations

from typing import Any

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


def pareto(name: NameArg, db: DbOption = DEFAULT_DB, as_json: JsonOption = False) -> None:
    """The trials on the campaign's Pareto front (feasible ones only) and the hypervolume
    after each trial (loads torch).

    Examples:

      tentacle results pareto two-objectives
      tentacle results pareto two-objectives --json
    """
    from orchestrator.reports.pareto import pareto_json, pareto_report

    with campaign_in(name, db) as (store, record):
        config = stored_config(record)
        if config is None:
            raise UserInputError(f"campaign {name!r}: its stored campaign file no longer validates")
        trials = store.trials(record.id)
    if not config.objectives:
        raise UserInputError(
            f"campaign {name!r} has one objective ({config.objective.metric}): a Pareto set "
            "needs two or more (objectives: in the campaign file); `tentacle results best "
            f"{name}` shows its best trial"
        )
    report = pareto_report(config, trials)
    doc = pareto_json(name, report)
    if as_json:
        emit_json(doc)
        return
    _print(name, report, doc)


def _print(name: str, report: Any, doc: dict[str, Any]) -> None:
    from orchestrator.console.number_format import num
    from orchestrator.console.table_fit import Column, print_table
    from orchestrator.metric_registry import AMPLITUDE

    console = results_console()
    if not report.front:
        console.print(f"campaign {name}: no feasible completed trial yet", soft_wrap=True)
        return
    columns = [
        Column("#", 0),
        Column("f (Hz)", 0),
        Column("A (deg)", 0),
        *(Column(m.header, 0) for m in report.metrics),
    ]
    rows = [
        [
            str(t.index),
            num(t.frequency_hz, 4),
            num(AMPLITUDE.to_display(AMPLITUDE.si(t.amplitude_deg)), 4),
            *(num(m.to_display(getattr(t, m.column)), 4) for m in report.metrics),
        ]
        for t in report.front
    ]
    print_table(console, f"Pareto set of {name}", columns, rows, min_columns=3)
    final = report.hypervolume[-1][1] if report.hypervolume else 0.0
    ref = ", ".join(
        f"{m.name} {num(m.to_display(v), 4)}"
        for m, v in zip(report.metrics, report.reference_point, strict=True)
    )
    console.print(
        f"{len(report.front)} on the front, {len(report.infeasible)} infeasible; "
        f"hypervolume {num(final, 4)} (reference point: {ref})"
    )
