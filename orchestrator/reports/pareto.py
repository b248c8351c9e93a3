"""A campaign's Pareto set of stored trials and its hypervolume after each trial.

The objectives are the campaign's ``objectives:`` (or its one ``objective:``); a trial takes
part when it completed, is not excluded and meets every outcome constraint (an infeasible
trial is kept and marked, never on the front). The hypervolume is BoTorch's
(``botorch.utils.multi_objective``: ``is_non_dominated`` and ``DominatedPartitioning``) in
the maximisation sense (a minimised objective negated), against the file's reference point
where given, else BoTorch's ``infer_reference_point`` of the final front, so the sequence
after each trial is on one scale. Imports torch.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from orchestrator.config import CampaignConfig
from orchestrator.config.outcomes import is_feasible
from orchestrator.metric_registry import Metric, metric
from orchestrator.store.records import TrialRecord
from orchestrator.trial_state import TrialStatus


@dataclass(frozen=True)
class ParetoReport:
    """The Pareto set and the hypervolume history of one campaign.

    Attributes:
        metrics: the objectives' registry metrics, in the file's order.
        maximize: one flag per objective.
        reference_point: the hypervolume's reference point (SI, each objective's own sense).
        front: the trials on the front (feasible, completed, not excluded), by index.
        infeasible: indices of completed trials that miss a constraint.
        hypervolume: ``(index, hypervolume)`` after each completed trial, in index order.
        completed: every completed trial that is not excluded, in index order (the ones the
            front and the hypervolume are taken over, feasible or not).
    """

    metrics: tuple[Metric, ...]
    maximize: tuple[bool, ...]
    reference_point: tuple[float, ...]
    front: list[TrialRecord] = field(default_factory=list)
    infeasible: list[int] = field(default_factory=list)
    hypervolume: list[tuple[int, float]] = field(default_factory=list)
    completed: list[TrialRecord] = field(default_factory=list)


def objectives_of(config: CampaignConfig) -> tuple[tuple[Metric, ...], tuple[bool, ...]]:
    """The campaign's objectives and their directions (the one ``objective:`` alone)."""
    if config.objectives:
        items = [(o.metric, o.direction) for o in config.objectives]
    else:
        items = [(config.objective.metric, config.objective.direction)]
    return tuple(metric(n) for n, _ in items), tuple(d == "maximize" for _, d in items)


def pareto_report(config: CampaignConfig, trials: Sequence[TrialRecord]) -> ParetoReport:
    """The Pareto set and hypervolume history of the stored ``trials`` (every attempt)."""
    import torch
    from botorch.utils.multi_objective.hypervolume import infer_reference_point
    from botorch.utils.multi_objective.pareto import is_non_dominated

    metrics, maximize = objectives_of(config)
    done = [
        t
        for t in sorted(trials, key=lambda t: (t.index, t.attempt))
        if t.status == TrialStatus.COMPLETED and t.excluded is None
    ]
    feasible, infeasible = [], []
    for t in done:
        values = [getattr(t, m.column) for m in metrics]
        ok = all(v is not None and math.isfinite(v) for v in values)
        if ok and is_feasible(config.constraints, t):
            feasible.append(t)
        else:
            infeasible.append(t.index)
    signs = torch.tensor([1.0 if up else -1.0 for up in maximize], dtype=torch.float64)
    y = torch.tensor(
        [[float(getattr(t, m.column)) for m in metrics] for t in feasible], dtype=torch.float64
    ).reshape(-1, len(metrics))
    signed = y * signs
    mask = is_non_dominated(signed) if len(feasible) else torch.zeros(0, dtype=torch.bool)
    front = [t for t, on in zip(feasible, mask.tolist(), strict=True) if on]
    ref = _reference(config, signed[mask], signs, infer_reference_point)
    history = _hypervolumes(config, done, feasible, signed, ref)
    return ParetoReport(
        metrics,
        maximize,
        tuple(float(v) for v in (ref * signs).tolist()),
        front,
        infeasible,
        history,
        done,
    )


def _reference(config: CampaignConfig, front: Any, signs: Any, infer: Any) -> Any:
    import torch

    k = len(signs)
    ref = infer(front) if len(front) else torch.zeros(k, dtype=torch.float64)
    for j, o in enumerate(config.objectives or []):
        given = o.reference_si()
        if given is not None:
            ref[j] = given * float(signs[j])
    return ref


def _hypervolumes(
    config: CampaignConfig,
    done: Sequence[TrialRecord],
    feasible: Sequence[TrialRecord],
    signed: Any,
    ref: Any,
) -> list[tuple[int, float]]:
    """The dominated hypervolume of the feasible trials up to each completed one."""
    from botorch.utils.multi_objective.box_decompositions.dominated import (
        DominatedPartitioning,
    )

    position = {id(t): i for i, t in enumerate(feasible)}
    out: list[tuple[int, float]] = []
    seen = 0
    for t in done:
        if id(t) in position:
            seen = position[id(t)] + 1
        if seen == 0:
            out.append((t.index, 0.0))
            continue
        part = DominatedPartitioning(ref_point=ref, Y=signed[:seen])
        out.append((t.index, float(part.compute_hypervolume())))
    return out


def pareto_json(name: str, report: ParetoReport) -> dict[str, Any]:
    """``results pareto --json``: SI values under the registry's JSON names."""
    from orchestrator.store.views import trial_json

    return {
        "campaign": name,
        "objectives": [
            {
                "metric": m.name,
                "json_name": m.json_name,
                "direction": "maximize" if up else "minimize",
            }
            for m, up in zip(report.metrics, report.maximize, strict=True)
        ],
        "reference_point": dict(
            zip((m.json_name for m in report.metrics), report.reference_point, strict=True)
        ),
        "front": [trial_json(t) for t in report.front],
        "infeasible": report.infeasible,
        "hypervolume": [{"index": i, "hypervolume": hv} for i, hv in report.hypervolume],
    }
