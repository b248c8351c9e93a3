"""The human tables and lines of ``tentacle results``: display units, fitting the terminal.

Angles are shown in degrees and every header names its unit (docs/interfaces.md, "Units");
the labels, units and conversions are the metric registry's. Numbers have four significant
digits (``orchestrator.console.number_format``) and are never cut:
``orchestrator.console.table_fit`` leaves whole columns out, by priority, when the terminal is too
narrow.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from orchestrator.console.number_format import num
from orchestrator.console.table_fit import Column, print_table
from orchestrator.metric_registry import (
    AMPLITUDE,
    FREQUENCY,
    METRICS,
    OFFSET,
    RATIO,
    SWIM_SPEED,
    THRUST,
    TIP_DEFLECTION,
    TWI,
    Metric,
    metric,
)

_SHOWN_METRICS = (TWI, TIP_DEFLECTION, THRUST)


def objective_metric(config: Any) -> Metric | None:
    """The registry's entry for the campaign's objective (None without a readable config)."""
    if config is None:
        return None
    try:
        return metric(config.objective.metric)
    except KeyError:
        return None


def shown(m: Metric, value: float | None, digits: int = 4) -> str:
    """A metric's SI value in its display unit, as text."""
    return num(m.to_display(value), digits)


def trials_title(record: Any, trials: Sequence[Any], config: Any) -> str:
    """``NAME: k of N trials (status; m attempts)``: slots as the budget counts them."""
    from orchestrator.store.views import finished_slots

    retries = config.failure_budget.retries if config is not None else 0
    done = finished_slots(list(trials), retries)
    budget = config.budget.max_trials if config is not None else None
    of = f" of {budget}" if budget is not None else ""
    attempts = f"; {len(trials)} attempts" if len(trials) != done else ""
    return f"{record.name}: {done}{of} trials ({record.status}{attempts})"


def print_trials(console: Any, record: Any, trials: Sequence[Any], config: Any) -> None:
    """``results show``: one row per attempt, the objective's columns kept first."""
    objective = objective_metric(config)
    with_truth = any(t.has_truth for t in trials)
    metrics = _shown_metrics(trials)
    columns = [
        Column("#", 0),
        Column("try", 3),
        Column("status", 0, "left"),
        Column(FREQUENCY.header, 0),
        Column(RATIO.header, 2),
        Column(AMPLITUDE.header, 0),
    ]
    # A campaign whose trials played more than one wave (a search over the shape) says which.
    waves = len({wave_text(t) for t in trials if t.wave_shape is not None}) > 1
    if waves:
        columns.append(Column("wave", 0, "left"))
    offsets = len({t.offset_deg for t in trials}) > 1  # a search over the offset
    if offsets:
        columns.append(Column(OFFSET.header, 0))
    for m in metrics:
        columns.append(Column(m.header, 0 if m is objective else 1))
    if with_truth:
        for m in _SHOWN_METRICS:
            columns.append(Column(f"true {m.header}", 2 if m is objective else 5))
    columns += [Column("phase", 4, "left"), Column("prop. (s)", 6), Column("trial (s)", 5)]
    marked = any(t.excluded is not None or t.notes for t in trials)
    if marked:
        columns.append(Column("excluded / notes", 1, "left"))
    rows = []
    for t in trials:
        row = [
            str(t.index),
            str(t.attempt),
            t.status if t.excluded is None else "excluded",
            num(t.frequency_hz),
            num(t.ratio, 3),
            num(t.amplitude_deg, 3),
        ]
        if waves:
            row.append(wave_text(t))
        if offsets:
            row.append(num(t.offset_deg, 3))
        row += [shown(m, getattr(t, m.column)) for m in metrics]
        if with_truth:
            row += [shown(m, getattr(t, f"truth_{m.column}")) for m in _SHOWN_METRICS]
        row += [t.proposal_phase or "-", num(t.proposal_seconds, 2), num(t.duration_seconds, 3)]
        if marked:
            row.append(marks_text(t))
        rows.append(row)
    styles = [None if t.excluded is None else "strike" for t in trials]
    print_table(console, trials_title(record, trials, config), columns, rows, styles=styles)


def wave_text(t: Any) -> str:
    """The played wave in a cell: ``sine``, ``asymmetric 0.3`` (its rise fraction), "-"
    for a trial that played none."""
    if t.wave_shape is None:
        return "-"
    return f"{t.wave_shape} {t.rise_fraction:.3g}" if t.rise_fraction is not None else t.wave_shape


def _shown_metrics(trials: Sequence[Any]) -> tuple[Metric, ...]:
    """The measured metrics' columns: the swimming speed too where a trial has one."""
    swims = any(getattr(t, SWIM_SPEED.column, None) is not None for t in trials)
    return (*_SHOWN_METRICS, SWIM_SPEED) if swims else _SHOWN_METRICS


def marks_text(t: Any) -> str:
    """An excluded trial's reason and a trial's notes, as one cell ("-" for none)."""
    parts = [] if t.excluded is None else [f"excluded: {t.excluded}"]
    parts += [f"note: {n}" for n in t.notes]
    return "; ".join(parts) or "-"


def best_line(name: str, top: Any, config: Any, completed: int) -> str:
    """``results best``: the best trial in one line, every angle in degrees."""
    objective = objective_metric(config)
    direction = config.objective.direction if config is not None else "maximize"
    if objective is None:
        value = f"objective = {num(top.objective, 5)}"
    else:
        unit = f" {objective.display_unit}" if objective.display_unit else ""
        value = f"{objective.label} = {shown(objective, top.objective, 5)}{unit}"
    return (
        f"{name}: best ({direction}) {value} at trial {top.index}: "
        f"f = {num(top.frequency_hz)} Hz (f/f0 = {num(top.ratio, 3)}), "
        f"A = {num(top.amplitude_deg, 3)} deg; TWI {shown(TWI, top.twi, 3)}, "
        f"tip deflection {shown(TIP_DEFLECTION, top.tip_deflection_rad)} deg, "
        f"thrust {shown(THRUST, top.thrust_mean_n, 3)} N{_swim_text(top)} "
        f"(of {completed} completed trials)"
    )


def _swim_text(top: Any) -> str:
    speed = getattr(top, SWIM_SPEED.column, None)
    if speed is None:
        return ""
    return f", swim speed {shown(SWIM_SPEED, speed)} {SWIM_SPEED.display_unit}"


def _display_of(json_name: str, objective: Metric | None) -> tuple[str, float] | None:
    """(header, SI->display scale) of a JSON name: a registry quantity, the objective's
    values in the objective's unit, any other ``*_rad`` in degrees."""
    for s in (FREQUENCY, RATIO, AMPLITUDE, OFFSET):
        if s.json_name == json_name:
            return s.header, s.display_scale
    for m in METRICS:
        if m.json_name == json_name:
            return m.header, m.display_scale
    if objective is not None and json_name in ("objective", "posterior_mean", "posterior_std"):
        unit = f" ({objective.display_unit})" if objective.display_unit else ""
        return f"{json_name.replace('_', ' ')}: {objective.label}{unit}", objective.display_scale
    if json_name.endswith("_rad"):
        return f"{json_name[:-4].replace('_', ' ')} (deg)", 180.0 / math.pi
    return None


def trial_fields(
    doc: dict[str, Any], units: dict[str, str], objective: Metric | None = None
) -> list[tuple[str, str]]:
    """``results trial``: (label, value) rows; SI quantities in their display unit."""
    skip = {"arrays", "rescores", "proposal", "scores", "recording", "faults", "truth"}
    rows: list[tuple[str, str]] = []
    for key, value in doc.items():
        if key in skip:
            continue
        display = _display_of(key, objective)
        if display is not None:
            header, scale = display
            rows.append((header, num(None if value is None else value * scale, 6)))
            continue
        unit = units.get(key)
        plain_unit = unit and not key.endswith(("_hz", "_seconds"))
        rows.append((f"{key} ({unit})" if plain_unit else key, num(value, 6)))
    for key, value in (doc["truth"] or {}).items():
        display = _display_of(key, None)
        header, scale = display if display is not None else (key, 1.0)
        rows.append((f"true {header}", num(None if value is None else value * scale, 6)))
    return rows


def print_workers(console: Any, campaigns: list[dict[str, Any]]) -> None:
    """A table of the workers (only when some campaign has any), under the campaign list;
    fitted to the terminal by whole columns (orchestrator/console/table_fit.py), never a cut
    cell."""
    rows = [(c["name"], w) for c in campaigns for w in c.get("workers") or ()]
    if not rows:
        return
    columns = [
        Column("campaign", 0, "left"),
        Column("worker", 0, "left"),
        Column("state", 0, "left"),
        Column("last heartbeat (UTC)", 1, "left"),
        Column("running", 1),
        Column("rig", 2, "left"),
    ]
    cells = [
        [
            campaign,
            w["name"],
            w["state"],
            w["last_heartbeat"][:19],
            "-" if w["running_trial"] is None else str(w["running_trial"]),
            w["rig"] or "-",
        ]
        for campaign, w in rows
    ]
    print_table(console, "Workers", columns, cells, min_columns=3)
