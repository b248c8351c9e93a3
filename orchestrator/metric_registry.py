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
        truth: True when the twin's truth of it has a ``truth_<column>`` column.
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
    truth: bool = True

    def to_display(self, value: float | None) -> float | None:
        """The SI value in the display unit (None stays None)."""
        return None if value is None else value * self.display_scale

    @property
    def header(self) -> str:
        """A column header or axis label with the display unit, e.g. ``tip deflection (deg)``."""
        return f"{self.label} ({self.display_unit})" if self.display_unit else self.label

    def display_text(self, display_value: float) -> str:
        """``name=value unit`` for the live panel and logs, e.g. ``tip_deflection=32.82 deg``
        (the campaign file's name, so the panel and the file say the same thing)."""
        unit = f" {self.display_unit}" if self.display_unit else ""
        return f"{self.name}={display_value:.4g}{unit}"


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

# The free robot's speed along its guide (robot: configuration free; estimators/swim.py).
SWIM_SPEED = Metric(
    "swim_speed",
    "swim_speed_m_s",
    "swim_speed_m_s",
    "swim_speed_m_s",
    "swim speed",
    "m/s",
    "cm/s",
    100.0,
    truth=False,
)

METRICS: tuple[Metric, ...] = (TWI, TIP_DEFLECTION, THRUST, THRUST_STD, SWIM_SPEED)
OBJECTIVE_METRICS: tuple[Metric, ...] = tuple(m for m in METRICS if m.objective)
_BY_NAME = {m.name: m for m in METRICS}


def metric(name: str) -> Metric:
    """The metric of a campaign-file name (``twi``, ``tip_deflection``, ``thrust``, ...).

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


@dataclass(frozen=True)
class Setting:
    """One field of a trial's setting (what the optimiser chooses), in the same unit rule.

    Attributes:
        column: the ``trials`` table column (unit in the name; the campaign file's unit).
        json_name: the name in ``--json``, exports and the API (SI, unit in the name).
        label: the human name in tables and plot axes.
        unit: the SI unit of the JSON value ("" for a ratio).
        display_unit: the unit people read it in.
        column_to_si: multiply the column's value by this for the SI (JSON) value.
        display_scale: multiply the SI value by this for ``display_unit``.
    """

    column: str
    json_name: str
    label: str
    unit: str
    display_unit: str
    column_to_si: float = 1.0
    display_scale: float = 1.0

    def si(self, column_value: float | None) -> float | None:
        """The stored column's value in SI (None stays None)."""
        return None if column_value is None else column_value * self.column_to_si

    def to_display(self, value: float | None) -> float | None:
        """The SI value in the display unit (None stays None)."""
        return None if value is None else value * self.display_scale

    @property
    def header(self) -> str:
        """A column header or axis label with the display unit, e.g. ``A (deg)``."""
        return f"{self.label} ({self.display_unit})" if self.display_unit else self.label


_DEG = math.pi / 180.0
FREQUENCY = Setting("frequency_hz", "frequency_hz", "f", "Hz", "Hz")
RATIO = Setting("ratio", "ratio", "f/f0", "", "")
AMPLITUDE = Setting("amplitude_deg", "amplitude_rad", "A", "rad", "deg", _DEG, 1.0 / _DEG)
OFFSET = Setting("offset_deg", "offset_rad", "offset", "rad", "deg", _DEG, 1.0 / _DEG)
SETTINGS: tuple[Setting, ...] = (FREQUENCY, AMPLITUDE, RATIO, OFFSET)


def units() -> dict[str, str]:
    """JSON name -> SI unit of every setting and metric (the ``units`` map of ``--json``)."""
    out = {s.json_name: s.unit or "f/f0" for s in SETTINGS}
    out.update({m.json_name: m.unit or "1 (dimensionless)" for m in METRICS})
    return out
