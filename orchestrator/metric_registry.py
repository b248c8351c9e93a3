"""The one table of a trial's metrics: what each is called where, and in which unit.

Every surface reads this table instead of spelling names itself: the runner (which score
attribute is the objective), the store (which column holds it), the views and ``--json``
(which JSON name), the CLI tables, the live panel and the plots (label and display unit).

Unit rule (docs/interfaces.md, "Units"): values are SI inside and in every machine-readable
name (columns, JSON, CSV/parquet: ``tip_deflection_rad``, ``thrust_mean_n``); angles are shown
in degrees in human displays, with the unit in the header. ``display_scale`` converts the SI
value into the display unit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Metric:
    """One metric of a trial.

    Attributes:
        name: the campaign file's objective name (``objective.metric``).
        score_attribute: the attribute of ``estimators.types.Scores`` holding it (SI).
        column: the ``trials`` table column (SI, unit in the name).
        json_name: the name in ``--json``, exports and the API (SI, unit in the name).
        label: the human name in tables, panels and plot axes.
        unit: the SI unit of the stored value ("" for a dimensionless index).
        display_unit: the unit people read it in.
        display_scale: multiply the SI value by this for ``display_unit``.
        objective: True when a campaign may optimise it.
        panel_key: the compact name in the live panel's lines (``tip_deg``); the name if "".
    """

    name: str
    score_attribute: str
    column: str
    json_name: str
    label: str
    unit: str
    display_unit: str
    display_scale: float
    objective: bool = True
    panel_key: str = ""

    def to_display(self, value: float | None) -> float | None:
        """The SI value in the display unit (None stays None)."""
        return None if value is None else value * self.display_scale

    @property
    def header(self) -> str:
        """A column header or axis label with the display unit, e.g. ``tip deflection (deg)``."""
        return f"{self.label} ({self.display_unit})" if self.display_unit else self.label

    @property
    def short(self) -> str:
        """The live panel's compact name, e.g. ``tip_deg``, ``thrust_N``, ``twi``."""
        return self.panel_key or self.name


TWI = Metric("twi", "twi", "twi", "twi", "TWI", "", "", 1.0)
TIP_DEFLECTION = Metric(
    "tip_deflection",
    "tip_deflection_rad",
    "tip_deflection_rad",
    "tip_deflection_rad",
    "tip deflection",
    "rad",
    "deg",
    180.0 / math.pi,
    panel_key="tip_deg",
)
THRUST = Metric(
    "thrust",
    "thrust_mean_n",
    "thrust_mean_n",
    "thrust_mean_n",
    "thrust",
    "N",
    "N",
    1.0,
    panel_key="thrust_N",
)
THRUST_STD = Metric(
    "thrust_std",
    "thrust_std_n",
    "thrust_std_n",
    "thrust_std_n",
    "thrust s.d.",
    "N",
    "N",
    1.0,
    objective=False,
)

METRICS: tuple[Metric, ...] = (TWI, TIP_DEFLECTION, THRUST, THRUST_STD)
OBJECTIVE_METRICS: tuple[Metric, ...] = tuple(m for m in METRICS if m.objective)
_BY_NAME = {m.name: m for m in METRICS}


def metric(name: str) -> Metric:
    """The metric of a campaign-file name (``twi``, ``tip_deflection``, ``thrust``).

    Raises:
        KeyError: naming the metric and the known ones.
    """
    try:
        return _BY_NAME[name]
    except KeyError:
        known = ", ".join(m.name for m in OBJECTIVE_METRICS)
        raise KeyError(f"unknown metric {name!r} (known: {known})") from None


def objective_names() -> tuple[str, ...]:
    """The names a campaign's ``objective.metric`` may take."""
    return tuple(m.name for m in OBJECTIVE_METRICS)
