"""``tentacle results rigs CAMPAIGN``: each rig of a multi-rig campaign, and whether they agree.

The document is orchestrator/reports/rig_agreement.py's (SI in ``--json``: radians, newtons); the
tables show degrees, and the thrust's relative differences in per cent of the pair's mean.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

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


def rigs(name: NameArg, db: DbOption = DEFAULT_DB, as_json: JsonOption = False) -> None:
    """The rigs (workers) of a campaign and whether their measurements of one setting agree.

    Examples:

      tentacle results rigs tank-campaign
      tentacle results rigs tank-campaign --db postgresql+psycopg://tentacle@server/tentacle --json
    """
    from orchestrator.campaign.setup import build_search_space
    from orchestrator.reports.rig_agreement import agreement
    from orchestrator.store.rig_reads import trial_leases

    with campaign_in(name, db) as (store, record):
        config = stored_config(record)
        if config is None:
            raise UserInputError(f"campaign {name!r}: its stored campaign file no longer validates")
        trials = store.trials(record.id)
        leases = trial_leases(store, record.id)
    metric, direction = objective_direction(record)
    twi_max = direction == "maximize" if metric == "twi" else True
    doc = agreement(
        build_search_space(config),
        trials,
        leases,
        twi_maximize=twi_max,
        cross_check_every=config.rigs.cross_check_every,
    )
    doc = {"campaign": name, "database": db, **doc, "units": _units()}
    if as_json:
        emit_json(doc)
        return
    _print(name, doc)


def _units() -> dict[str, str]:
    from orchestrator.metric_registry import units

    out = {k: v for k, v in units().items() if k in ("frequency_hz", "amplitude_rad")}
    out.update(
        {
            "twi": "1 (dimensionless)",
            "tip_deflection_rad": "rad",
            "thrust_mean_n": "N (relative_difference: a fraction of the pair's mean)",
        }
    )
    return out


# ------------------------------------------------------------------------------ tables


def _fmt(value: Any, digits: int = 4) -> str:
    from orchestrator.console.number_format import num

    return num(value, digits)


def _shown(json_name: str, value: float | None, relative: bool = False) -> str:
    """An SI value (or a relative difference) in its display unit."""
    from orchestrator.metric_registry import METRICS

    if value is None:
        return "-"
    if relative:
        return f"{100.0 * value:+.3g} %"
    (m,) = [m for m in METRICS if m.json_name == json_name]
    return _fmt(m.to_display(value), 3)


def _print(name: str, doc: dict[str, Any]) -> None:
    from orchestrator.console.table_fit import Column, print_table

    console = results_console()
    if not doc["rigs"]:
        console.print(f"campaign {name}: no trial was run by a worker (a single-rig campaign)")
        return
    columns = [
        Column("worker", 0, "left"),
        Column("port", 2, "left"),
        Column("identity", 4, "left"),
        Column("calibration", 1, "left"),
        Column("estimator", 3, "left"),
        Column("completed", 0),
        Column("best TWI", 1),
    ]
    cells = [
        [
            r["worker"],
            r["port"] or "-",
            r["rig_identity"] or "-",
            _calibration(r),
            (r["estimator_hash"] or "-")[:12],
            str(r["trials_completed"]),
            _fmt(r["best_twi"], 4),
        ]
        for r in doc["rigs"]
    ]
    print_table(console, f"Rigs of {name}", columns, cells, min_columns=3)
    _print_settings(console, doc)
    _print_summary(console, doc)
    if doc["hint"]:
        console.print(doc["hint"])


def _calibration(row: dict[str, Any]) -> str:
    from orchestrator.reports.rig_agreement import calibration_text

    text = calibration_text(row["calibration"])
    return text if row["configurations"] == 1 else f"{text} (changed: {row['configurations']})"


def _print_settings(console: Any, doc: dict[str, Any]) -> None:
    from orchestrator.console.table_fit import Column, print_table
    from orchestrator.metric_registry import AMPLITUDE

    rows: list[list[str]] = []
    for s in doc["settings"]:
        names = sorted(s["rigs"])
        for i, a in enumerate(names):
            for b in names[i + 1 :]:
                va, vb = s["rigs"][a], s["rigs"][b]
                rows.append(
                    [
                        _fmt(s["frequency_hz"], 4),
                        _fmt(AMPLITUDE.to_display(s["amplitude_rad"]), 3),
                        f"{b} - {a}",
                        *(_delta(key, va, vb) for key in _KEYS),
                    ]
                )
    if not rows:
        return
    columns = [
        Column("f (Hz)", 0),
        Column("A (deg)", 0),
        Column("rigs", 0, "left"),
        Column("d TWI", 0),
        Column("d tip deflection (deg)", 1),
        Column("d thrust (N)", 1),
    ]
    print_table(console, "Settings measured on several rigs", columns, rows, min_columns=4)


_KEYS = ("twi", "tip_deflection_rad", "thrust_mean_n")


def _delta(key: str, a: dict[str, Any], b: dict[str, Any]) -> str:
    if a[key] is None or b[key] is None:
        return "-"
    return _shown(key, b[key] - a[key])


def _print_summary(console: Any, doc: dict[str, Any]) -> None:
    from orchestrator.console.table_fit import Column, print_table

    labels = {
        "twi": "TWI",
        "tip_deflection_rad": "tip (deg)",
        "thrust_mean_n": "thrust (%)",  # relative: per cent of the pair's mean thrust
    }
    pairs = doc["pairs"]
    one_pair = len(pairs) == 1  # then the pair is named in the title, not on every row
    rows = []
    for p in pairs:
        for key, m in p["metrics"].items():
            relative = m["statistic"] == "relative_difference"
            row = [  # in the order of the columns below
                labels[key],
                _shown(key, m["mean"], relative),
                _interval(key, m["ci95"], relative),
                str(m["n_pairs"]),
                _shown(key, m["tolerance"], relative).lstrip("+"),
                _fmt(m["ratio_of_means"], 3),
                m["verdict"],
            ]
            rows.append(row if one_pair else [p["difference"], *row])
    # What a reader needs first: the verdict, the mean difference and its interval; the
    # tolerance, the ratio of means and n after them (all in --json).
    columns = [
        Column("metric", 0, "left"),
        Column("mean d", 0),
        Column("95% CI", 1),
        Column("n", 2),
        Column("tolerance", 3),
        Column("ratio", 3),
        Column("verdict", 0, "left"),
    ]
    if one_pair:
        title = f"Agreement, {pairs[0]['difference']} (thrust in % of the pair's mean)"
    else:
        columns.insert(0, Column("rigs", 0, "left"))
        title = "Agreement (second rig - first; thrust in % of the pair's mean)"
    print_table(console, title, columns, rows, min_columns=3)


def _interval(key: str, ci: Sequence[float] | None, relative: bool) -> str:
    if ci is None:
        return "-"
    return f"[{_shown(key, ci[0], relative)}, {_shown(key, ci[1], relative)}]"
