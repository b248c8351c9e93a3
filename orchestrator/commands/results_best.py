"""`tentacle results best`: the best trial of a campaign and, with ``--model``, the best by
the model (the GP refitted as the next proposal would fit it; docs/optimiser.md, "The best
by the model").

Without ``--model`` nothing heavy is imported; ``--model`` loads torch and BoTorch.
"""

from __future__ import annotations

from typing import Annotated, Any

import typer

from orchestrator.commands.results_common import (
    DEFAULT_DB,
    DbOption,
    JsonOption,
    NameArg,
    campaign_in,
    emit_json,
    objective_direction,
    results_console,
    stored_config,
)
from orchestrator.errors import UserInputError
from orchestrator.trial_state import TrialStatus

ModelOption = Annotated[
    bool,
    typer.Option(
        "--model",
        help="Also the setting where the refitted GP's posterior mean is best, with its "
        "95 % credible interval (loads torch).",
    ),
]


def best(
    name: NameArg,
    db: DbOption = DEFAULT_DB,
    as_json: JsonOption = False,
    model: ModelOption = False,
) -> None:
    """The completed trial with the best objective (the campaign's metric and direction).

    With --model, also the best by the model (docs/optimiser.md).

    Examples:

      tentacle results best dry-run
      tentacle results best dry-run --model --json
    """
    from orchestrator.config.outcomes import is_feasible
    from orchestrator.store.views import UNITS, best_trial, trial_json

    with campaign_in(name, db) as (store, record):
        trials = store.trials(record.id)
    metric, direction = objective_direction(record)
    cfg = stored_config(record)
    constraints = None if cfg is None else cfg.constraints
    # With outcome constraints the best is the best feasible trial (docs/campaign-file.md).
    top = best_trial(
        trials, direction, (lambda t: is_feasible(constraints, t)) if constraints else None
    )
    completed = sum(t.status == TrialStatus.COMPLETED for t in trials)
    by_model = _best_by_model(record, trials) if model else None
    if as_json:
        doc = {
            "campaign": name,
            "objective": {"metric": metric, "direction": direction},
            "completed_trials": completed,
            "units": UNITS,
            "best": None if top is None else trial_json(top),
        }
        if constraints:
            doc["constraints"] = [c.text() for c in constraints]
            doc["infeasible"] = [
                t.index
                for t in trials
                if t.status == TrialStatus.COMPLETED and not is_feasible(constraints, t)
            ]
        if model:
            from orchestrator.reports.best_by_model import UNITS as MODEL_UNITS

            doc["units"] = UNITS | MODEL_UNITS
            doc["best_by_model"] = by_model
        emit_json(doc)
        return
    console = results_console()
    if top is None:
        console.print(f"{name}: no completed trial yet", soft_wrap=True)
        return
    from orchestrator.reports.tables import best_line

    console.print(best_line(name, top, stored_config(record), completed), soft_wrap=True)
    if model:
        _print_best_by_model(name, by_model, stored_config(record))


def _best_by_model(record: Any, trials: Any) -> dict[str, Any] | None:
    """``--model``: the best by the model (None below two completed trials); exit 2 when
    the stored campaign file no longer validates or its rigs differ."""
    from orchestrator.reports.best_by_model import best_by_model

    config = stored_config(record)
    if config is None:
        raise UserInputError(
            f"campaign {record.name!r}: its stored campaign file no longer validates, so "
            "there is no search space to refit the model on"
        )
    if config.rigs.differ:
        raise UserInputError(
            f"campaign {record.name!r}: --model is not offered when rigs.differ is true "
            "(the rig is an input of the model; docs/multi-rig.md)"
        )
    return best_by_model(config, trials)


def _print_best_by_model(name: str, doc: dict[str, Any] | None, config: Any) -> None:
    console = results_console()
    if doc is None:
        console.print(f"{name}: the model needs two completed trials", soft_wrap=True)
        return
    from orchestrator.console.table_fit import Column, print_table
    from orchestrator.metric_registry import AMPLITUDE, FREQUENCY
    from orchestrator.metric_registry import metric as registry_metric
    from orchestrator.reports.best_by_model import best_rows

    header = registry_metric(config.objective.metric).header
    columns = [
        Column("", 0, "left"),
        Column("trial", 0),
        Column(FREQUENCY.header, 0),
        Column(AMPLITUDE.header, 0),
        Column(f"posterior mean: {header}", 0),
        Column(f"{doc['credibility']:.0%} credible interval", 1),
        Column("measured", 1),
    ]
    title = (
        f"{name}: the GP refitted on {doc['fitted_on']} completed trials "
        f"({config.objective.direction} {config.objective.metric})"
    )
    print_table(console, title, columns, best_rows(doc, config), min_columns=4)
