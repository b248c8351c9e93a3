"""Several objectives and outcome constraints: the campaign file's ``objectives:`` and
``constraints:`` sections, and the rules that tie them to ``objective:`` and the optimiser.

Both are absent by default and then left out of the canonical dump (so of the config hash):
a campaign file without them means exactly what it meant before they existed. Values follow
the registry's unit rule (orchestrator/metric_registry.py): an angle metric's bound or
reference point is written in degrees with a ``_deg`` key (``max_deg: 30``), any other
metric's in its SI unit with a plain key (``min: 0.5``, ``max: 0.02`` N).
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import Field

from orchestrator.config.schema import ConfigModel
from orchestrator.metric_registry import Metric, metric

MetricName = Literal["twi", "tip_deflection", "thrust", "swim_speed"]
ConstraintMetricName = Literal["twi", "tip_deflection", "thrust", "thrust_std", "swim_speed"]
# Optimiser names that take several outcomes (the rest model one objective alone).
OUTCOME_ACQUISITIONS = ("qlognehvi", "qlognei")
Problem = tuple[tuple[str | int, ...], str]


def _is_angle(m: Metric) -> bool:
    return m.display_unit == "deg"


def _si(m: Metric, plain: float | None, deg: float | None) -> float | None:
    """A file value (plain SI, or degrees for an angle metric) in SI."""
    if deg is not None:
        return deg / m.display_scale
    return plain


class ObjectiveItem(ConfigModel):
    """One of several objectives; ``reference``/``reference_deg``: the hypervolume's
    reference point on this objective (a value worse than any that matters)."""

    metric: MetricName
    direction: Literal["maximize", "minimize"] = "maximize"
    reference: float | None = None
    reference_deg: float | None = None

    def reference_si(self) -> float | None:
        return _si(metric(self.metric), self.reference, self.reference_deg)


class ConstraintItem(ConfigModel):
    """An outcome constraint: the trial is feasible when its metric lies within the bounds."""

    metric: ConstraintMetricName
    min: float | None = None
    max: float | None = None
    min_deg: float | None = None
    max_deg: float | None = None

    def bounds_si(self) -> tuple[float, float]:
        """(lower, upper) in SI, -inf/inf for an open side."""
        m = metric(self.metric)
        lo = _si(m, self.min, self.min_deg)
        hi = _si(m, self.max, self.max_deg)
        return (-math.inf if lo is None else lo, math.inf if hi is None else hi)

    def text(self) -> str:
        """``tip_deflection <= 30 deg`` as a person reads it."""
        m = metric(self.metric)
        unit = f" {m.display_unit}" if m.display_unit else ""
        lo, hi = self.bounds_si()
        parts = []
        if math.isfinite(lo):
            parts.append(f"{self.metric} >= {lo * m.display_scale:g}{unit}")
        if math.isfinite(hi):
            parts.append(f"{self.metric} <= {hi * m.display_scale:g}{unit}")
        return " and ".join(parts)


ObjectivesList = list[ObjectiveItem]
ConstraintsList = list[ConstraintItem]
OBJECTIVES_FIELD = Field(default=None, min_length=2, max_length=4, exclude_if=lambda v: v is None)
CONSTRAINTS_FIELD = Field(default=None, min_length=1, max_length=8, exclude_if=lambda v: v is None)


def outcome_checks(
    objectives: ObjectivesList | None,
    constraints: ConstraintsList | None,
    objective_given: bool,
    acquisition: str,
    acquisition_given: bool,
) -> list[Problem]:
    """The rules across sections: ``objective:`` or ``objectives:``, not both; each bound
    in its metric's unit; an acquisition that models several outcomes."""
    errors: list[Problem] = []
    if objectives is not None and objective_given:
        errors.append(
            (
                ("objectives",),
                "objective: and objectives: together; keep one (objectives: for two or more)",
            )
        )
    for i, item in enumerate(objectives or []):
        errors += _unit_keys(
            ("objectives", i), item.metric, item.reference, item.reference_deg, "reference"
        )
    names = [o.metric for o in objectives or []]
    if len(set(names)) != len(names):
        errors.append((("objectives",), f"a metric stands twice: {', '.join(names)}"))
    for i, c in enumerate(constraints or []):
        where = ("constraints", i)
        errors += _unit_keys(where, c.metric, c.min, c.min_deg, "min")
        errors += _unit_keys(where, c.metric, c.max, c.max_deg, "max")
        lo, hi = c.bounds_si()
        if not (math.isfinite(lo) or math.isfinite(hi)):
            errors.append((where, "a constraint needs a bound (min or max)"))
        elif lo > hi:
            errors.append((where, "min is above max: no trial could be feasible"))
    several = objectives is not None or constraints is not None
    if acquisition == "qlognehvi" and objectives is None:
        errors.append(
            (("optimiser", "acquisition"), "qlognehvi needs two or more objectives (objectives:)")
        )
    if acquisition == "qlognei" and objectives is not None:
        errors.append((("optimiser", "acquisition"), "qlognei takes one objective; use qlognehvi"))
    if several and acquisition_given and acquisition not in (*OUTCOME_ACQUISITIONS, "random"):
        errors.append(
            (
                ("optimiser", "acquisition"),
                f"{acquisition} models one objective alone; with objectives: or constraints: "
                f"use one of {', '.join(OUTCOME_ACQUISITIONS)} or random (or leave it out)",
            )
        )
    return errors


def _unit_keys(
    where: tuple[str | int, ...], name: str, plain: float | None, deg: float | None, key: str
) -> list[Problem]:
    angle = _is_angle(metric(name))
    if angle and plain is not None:
        return [((*where, key), f"{name} is an angle: write {key}_deg (degrees)")]
    if not angle and deg is not None:
        unit = metric(name).unit or "dimensionless"
        return [((*where, f"{key}_deg"), f"{name} is not an angle: write {key} ({unit})")]
    return []


def outcome_acquisition(objectives: ObjectivesList | None, acquisition: str, given: bool) -> str:
    """The acquisition a campaign with outcomes runs: the file's, else ``qlognehvi`` for
    several objectives and ``qlognei`` for one objective with constraints."""
    if given:
        return acquisition
    return "qlognehvi" if objectives is not None else "qlognei"


def constraint_columns(constraints: ConstraintsList | None) -> list[str]:
    """The ``trials`` columns the constraints read, in their order."""
    return [metric(c.metric).column for c in constraints or []]


def objective_columns(objectives: ObjectivesList | None) -> list[str]:
    """The ``trials`` columns of the objectives, in their order."""
    return [metric(o.metric).column for o in objectives or []]


def is_feasible(constraints: ConstraintsList | None, row: object) -> bool:
    """Whether a trial (any object with the ``trials`` columns as attributes) meets every
    constraint; a missing value is infeasible. No constraints: always feasible."""
    for c in constraints or []:
        value = getattr(row, metric(c.metric).column, None)
        lo, hi = c.bounds_si()
        if value is None or not math.isfinite(value) or not (lo <= value <= hi):
            return False
    return True
