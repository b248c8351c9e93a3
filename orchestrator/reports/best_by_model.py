"""The best by the model of a stored campaign: ``results best --model``, the figures and the
dashboard read it from here.

The stored trials become the optimiser's history as the campaign loop reads them (the last
attempt of each slot; completed trials with their objective metric, abandoned ones avoided)
and the GP is refitted by ``orchestrator.optimiser.model_best`` as the next proposal would
fit it, warm-started from the last stored proposal's hyperparameters. Imports torch (inside
the functions): only the ``--model`` paths call it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from orchestrator.trial_state import TrialStatus

if TYPE_CHECKING:
    from orchestrator.config import CampaignConfig
    from orchestrator.store import TrialRecord

# The JSON names this document adds to the store's units map (docs/interfaces.md, "Units").
UNITS = {
    "ci_low": "the objective metric's unit",
    "ci_high": "the objective metric's unit",
    "distance_unit": "1 (the search space scaled to the unit square)",
}


def _history(config: CampaignConfig, trials: Sequence[TrialRecord]) -> tuple[list[Any], list[Any]]:
    """(observations, their trials) from the last attempt of each slot, and the warm start."""
    from orchestrator.campaign.slots import objective_value
    from orchestrator.optimiser.types import Observation

    last: dict[int, TrialRecord] = {}
    for t in sorted(trials, key=lambda t: (t.index, t.attempt)):
        last[t.index] = t
    observations, records = [], []
    for t in last.values():
        if t.excluded is not None:
            continue  # `results exclude`: the model forgets it, as the proposer does (slots.py)
        value = objective_value(config, t) if t.status == TrialStatus.COMPLETED else None
        if value is not None:
            observations.append(Observation(t.frequency_hz, t.amplitude_deg, value))
        elif t.status == TrialStatus.ABANDONED:
            observations.append(
                Observation(t.frequency_hz, t.amplitude_deg, None, TrialStatus.ABANDONED)
            )
        else:
            continue
        records.append(t)
    return observations, records


def _warm_start(trials: Sequence[TrialRecord]) -> dict[str, Any] | None:
    """The last stored proposal's hyperparameters (what the next proposal starts from)."""
    warm = None
    for t in sorted(trials, key=lambda t: (t.index, t.attempt)):
        if t.proposal and t.proposal.get("hyperparameters") is not None:
            warm = t.proposal["hyperparameters"]
    return warm


def best_by_model(config: CampaignConfig, trials: Sequence[TrialRecord]) -> dict[str, Any] | None:
    """The best by the model and the best observed trial by posterior mean (SI, JSON-able);
    None below two completed trials. ValueError for a campaign whose rigs differ."""
    from orchestrator.campaign.setup import build_proposer
    from orchestrator.optimiser import Proposer
    from orchestrator.optimiser.model_best import model_best

    observations, records = _history(config, trials)
    if sum(o.status == TrialStatus.COMPLETED for o in observations) < 2:
        return None
    proposer = build_proposer(config)
    if not isinstance(proposer, Proposer):  # the search over the wave: (f, A) models only
        raise ValueError("the best by the model is of (f, A) campaigns, not a search over the wave")
    best = model_best(proposer, observations, _warm_start(trials))
    nearest = records[best.nearest_index]

    def at(point: Any, i: int) -> dict[str, Any]:
        return point.to_dict() | {"index": records[i].index, "objective": observations[i].value}

    return {
        "credibility": best.credibility,
        "fitted_on": best.n_observations,
        "model": best.model.to_dict()
        | {
            "nearest_trial": {
                "index": nearest.index,
                "objective": observations[best.nearest_index].value,
                "distance_unit": best.nearest_distance,
            }
        },
        "observed": at(best.observed, best.observed_index),
        "measured": at(best.measured, best.measured_index),
    }


def best_or_none(config: CampaignConfig, trials: Sequence[TrialRecord]) -> dict[str, Any] | None:
    """:func:`best_by_model` for the figures and the dashboard: None where it is not
    offered (rigs that differ) as well as below two completed trials."""
    return None if config.rigs.differ else best_by_model(config, trials)


def best_rows(doc: dict[str, Any], config: CampaignConfig) -> list[list[str]]:
    """``results best --model``'s table rows: the model's best, the best observed setting by
    posterior mean and the best measured trial, each in display units."""
    from orchestrator.console.number_format import num
    from orchestrator.metric_registry import AMPLITUDE, metric

    objective = metric(config.objective.metric)

    def shown(si: float | None) -> str:
        return num(objective.to_display(si), 4)

    def row(what: str, trial: str, point: dict[str, Any], observed: float | None) -> list[str]:
        return [
            what,
            trial,
            num(point["frequency_hz"], 4),
            num(AMPLITUDE.to_display(point["amplitude_rad"]), 4),
            shown(point["posterior_mean"]),
            f"{shown(point['ci_low'])} to {shown(point['ci_high'])}",
            shown(observed),
        ]

    near = doc["model"]["nearest_trial"]
    return [
        row("best by the model", f"near {near['index']}", doc["model"], near["objective"]),
        *(
            row(what, str(doc[key]["index"]), doc[key], doc[key]["objective"])
            for what, key in (
                ("best observed, by the model", "observed"),
                ("best observed, as measured", "measured"),
            )
        ),
    ]
