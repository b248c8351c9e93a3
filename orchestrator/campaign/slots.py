"""What the stored attempts say about a campaign, slot by slot (read by the loop).

Trials are *slots* ``index = 0, 1, 2, ...``; each slot has one or more *attempts*. Every
decision of the loop is taken from this reduction of what the database holds, never from
what the running process remembers, so a resumed campaign continues exactly as the
uninterrupted one would have.

Two marks change what a slot gives the model, both read from the database too: an
*excluded* trial (``results exclude``, from the audit log) keeps its slot, its rows and its
data but is no observation and never ``best``; an *imported* one (``results import``) is an
observation that was never run here, so it counts toward no budget and no failure run.
"""

from __future__ import annotations

import datetime as dt
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from orchestrator.config import CampaignConfig
from orchestrator.config.outcomes import constraint_columns, is_feasible, objective_columns
from orchestrator.errors import RunFailed
from orchestrator.metric_registry import metric
from orchestrator.optimiser.types import Observation
from orchestrator.store.records import TrialRecord
from orchestrator.store.views import best_trial
from orchestrator.trial_state import TrialStatus


@dataclass(frozen=True)
class SlotState:
    """What the stored attempts say about the campaign, slot by slot."""

    observations: list[Observation]  # index order
    finished_slots: int  # slots that ended completed, abandoned or failed past its retries
    next_index: int
    retry: TrialRecord | None  # the slot to re-run (interrupted, or failed within retries)
    warm_start: dict[str, Any] | None
    consecutive_failures: int
    total_failures: int
    counts: dict[str, int]
    best: TrialRecord | None
    wall_seconds: float


def objective_value(config: CampaignConfig, trial: TrialRecord) -> float | None:
    """The trial's stored objective metric (its registry column), as the optimiser sees it."""
    value = getattr(trial, metric(config.objective.metric).column)
    return None if value is None else float(value)


def outcome_values(
    config: CampaignConfig, trial: TrialRecord, index: int
) -> tuple[float, ...] | None:
    """The objectives' then the constrained metrics' stored values (SI), for a campaign with
    ``objectives:`` or ``constraints:``; None for any other (the one-objective proposer)."""
    if not config.has_outcomes:
        return None
    objectives = objective_columns(config.objectives) or [metric(config.objective.metric).column]
    values = []
    for column in (*objectives, *constraint_columns(config.constraints)):
        value = getattr(trial, column)
        if value is None or not math.isfinite(value):
            raise RunFailed(f"trial {index} is stored completed without a value of {column}")
        values.append(float(value))
    return tuple(values)


def feasibility(config: CampaignConfig) -> Callable[[TrialRecord], bool] | None:
    """The campaign's outcome constraints as a test of a trial (None without any)."""
    if not config.constraints:
        return None
    constraints = config.constraints
    return lambda t: is_feasible(constraints, t)


def _avoided(last: TrialRecord) -> Observation:
    return Observation(
        last.frequency_hz,
        last.amplitude_deg,
        None,
        TrialStatus.ABANDONED,
        rig=last.worker,
        **wave_of(last),
    )


def wave_of(trial: TrialRecord) -> dict[str, Any]:
    """The wave's own fields of a trial a search over the wave proposed (its stored
    proposal's setting): none for an (f, A) trial, whose observation is as before."""
    setting = (trial.proposal or {}).get("setting")
    if not isinstance(setting, dict):
        return {}
    return {k: setting[k] for k in ("offset_deg", "shape", "rise_fraction") if k in setting}


def _consecutive_failures(trials: Sequence[TrialRecord]) -> int:
    """Failed attempts in a row, in the order they ran (imported trials never ran here)."""
    ran = [t for t in trials if not t.imported]
    ordered = sorted(ran, key=lambda t: (t.started_at or dt.datetime.min, t.id))
    consecutive = 0
    for t in ordered:
        if t.status == TrialStatus.FAILED:
            consecutive += 1
        elif t.status in (TrialStatus.COMPLETED, TrialStatus.ABANDONED):
            consecutive = 0
    return consecutive


def slot_state(config: CampaignConfig, trials: Sequence[TrialRecord]) -> SlotState:
    """Reduce the stored attempts (ordered by index, attempt) to what the loop needs next."""
    by_index: dict[int, list[TrialRecord]] = {}
    for t in trials:
        by_index.setdefault(t.index, []).append(t)
    observations: list[Observation] = []
    finished = 0
    retry: TrialRecord | None = None
    warm: dict[str, Any] | None = None
    counts: dict[str, int] = {}
    retries_allowed = config.failure_budget.retries
    for index in sorted(by_index):
        attempts = by_index[index]
        for a in attempts:
            counts[a.status] = counts.get(a.status, 0) + 1
        last = attempts[-1]
        if last.proposal and last.proposal.get("hyperparameters") is not None:
            warm = last.proposal["hyperparameters"]
        status = TrialStatus(last.status)
        if status is TrialStatus.COMPLETED and last.excluded is not None:
            finished += 1  # kept, not re-run, left out of the model
        elif status is TrialStatus.COMPLETED:
            value = objective_value(config, last)
            if value is None or not math.isfinite(value):
                raise RunFailed(f"trial {index} is stored completed without an objective value")
            duration = last.duration_seconds if last.duration_seconds else None
            observations.append(
                Observation(
                    last.frequency_hz,
                    last.amplitude_deg,
                    value,
                    TrialStatus.COMPLETED,
                    duration,
                    rig=last.worker,  # None on a single-rig run
                    outcomes=outcome_values(config, last, index),
                    **wave_of(last),
                )
            )
            finished += 0 if last.imported else 1
        elif status is TrialStatus.ABANDONED:
            observations.append(_avoided(last))
            finished += 1
        elif status is TrialStatus.FAILED:
            failed = sum(1 for a in attempts if a.status == TrialStatus.FAILED)
            if failed > retries_allowed:
                # Given up: avoided from now on, like an abandoned setting (the row stays failed).
                observations.append(_avoided(last))
                finished += 1
            elif retry is None:
                retry = last
        elif status is TrialStatus.INTERRUPTED:
            if retry is None:
                retry = last
        else:  # running or proposed: settle_running() runs first, so this is a bug
            raise RunFailed(f"trial {index} attempt {last.attempt} is still {last.status!r}")
    ordered = sorted(trials, key=lambda t: (t.index, t.attempt))
    return SlotState(
        observations=observations,
        finished_slots=finished,
        next_index=(max(by_index) + 1) if by_index else 0,
        retry=retry,
        warm_start=warm,
        consecutive_failures=_consecutive_failures(trials),
        total_failures=counts.get(TrialStatus.FAILED, 0),
        counts=counts,
        best=best_trial(ordered, config.objective.direction, feasibility(config)),
        wall_seconds=sum(t.wall_seconds or 0.0 for t in trials),
    )
