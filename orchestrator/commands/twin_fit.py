"""``tentacle twin fit``: the twin's parameters identified from a rig's stored trials.

``tentacle twin fit --db results.db --campaign NAME --material dragonskin --out my.yaml``
replays every completed trial's recording (commanded angle, servo encoder, tared load cell,
pressures) on the base preset, fits the parameters of drivers.sim.twin_fit by least squares,
prints the parameters with their uncertainties, which the data cannot identify and the
residuals, and writes a preset file (drivers.sim.preset_file) that ``sim://my.yaml`` and
``tentacle twin sweep --preset my.yaml`` run.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer

from orchestrator.console.terminal import stderr_console, table_console
from orchestrator.errors import UserInputError

_STREAM_UNITS = {"angle": "rad", "thrust": "N", "pressure": "kPa"}


def _trial_indexes(text: str | None) -> set[int] | None:
    if text is None:
        return None
    try:
        picked = {int(part) for part in text.split(",") if part.strip()}
    except ValueError:
        raise UserInputError(f"--trials {text!r}: expected trial indexes, e.g. 0,1,2") from None
    if not picked or min(picked) < 0:
        raise UserInputError(f"--trials {text!r}: expected trial indexes >= 0, e.g. 0,1,2")
    return picked


def load_recordings(db: str, campaign: str, trials: set[int] | None) -> list[Any]:
    """The recordings of the campaign's completed, not excluded trials (last attempts)."""
    from orchestrator.commands.results_common import campaign_in
    from orchestrator.trial_state import TrialStatus

    with campaign_in(campaign, db) as (store, record):
        rows = [
            t
            for t in store.trials(record.id)
            if t.status == TrialStatus.COMPLETED and t.excluded is None
        ]
        if trials is not None:
            missing = sorted(trials - {t.index for t in rows})
            if missing:
                raise UserInputError(
                    f"--trials: campaign {campaign!r} has no completed trial {missing[0]}"
                )
            rows = [t for t in rows if t.index in trials]
        recordings = [store.load_recording(t.id) for t in rows]
    found = [r for r in recordings if r is not None]
    if not found:
        raise UserInputError(f"campaign {campaign!r} in {db} has no completed trial to fit to")
    return found


def fit(
    db: Annotated[str, typer.Option(help="Results database (SQLite path or URL).")],
    campaign: Annotated[str, typer.Option(help="Campaign whose trials are the recordings.")],
    out: Annotated[Path, typer.Option(help="Preset file to write (.yaml).")],
    material: Annotated[
        str, typer.Option(help="Base preset: dragonskin or ecoflex.")
    ] = "dragonskin",
    name: Annotated[
        str | None, typer.Option(help="The fitted twin's name (default: the file's stem).")
    ] = None,
    trials: Annotated[
        str | None, typer.Option(help="Only these trial indexes, e.g. 0,1,2 (default: all).")
    ] = None,
    max_evaluations: Annotated[
        int,
        typer.Option(min=2, max=500, help="Most steps' misfit evaluations per least-squares run."),
    ] = 40,
    json_out: Annotated[bool, typer.Option("--json", help="Print one JSON document.")] = False,
) -> None:
    """Fit the twin's stiffness, drag, servo lag, damping and pressure gain to stored trials."""
    from drivers.sim.presets import PRESETS

    if material not in PRESETS:
        raise UserInputError(f"--material: must be one of {', '.join(PRESETS)}, got {material!r}")
    if out.suffix.lower() not in (".yaml", ".yml"):
        raise UserInputError(f"--out {out}: a preset file ends in .yaml or .yml")
    if not out.parent.exists():
        raise UserInputError(f"--out {out}: folder {out.parent} does not exist")
    if name is not None and not (name.strip() and name.isprintable()):
        raise UserInputError(f"--name {name!r}: must be a non-empty printable name")
    picked = _trial_indexes(trials)
    recordings = load_recordings(db, campaign, picked)

    from drivers.sim.preset_file import PresetFile, write_preset_file
    from drivers.sim.twin_fit import fit_twin

    with stderr_console().status(f"fitting the twin to {len(recordings)} trials"):
        result = fit_twin(PRESETS[material], recordings, max_evaluations=max_evaluations)
    report = _report(result, material, campaign)
    preset = PresetFile(
        format="tentacle-twin-preset",
        version=1,
        material=name or out.stem,
        base=material,
        params={k: v for k, v in result.fitted.items() if k not in result.unidentifiable},
        uncertainty=result.uncertainty(),
        fit=report,
    )
    write_preset_file(out, preset)
    if json_out:
        typer.echo(json.dumps({"path": str(out), **report}))
        return
    _print_fit(report, out)


def _report(result: Any, material: str, campaign: str) -> dict[str, Any]:
    from drivers.sim.presets import PRESETS

    base = PRESETS[material]
    return {
        "campaign": campaign,
        "recordings": result.recordings,
        "evaluations": result.evaluations,
        "parameters": [
            {
                "name": k,
                "base": float(getattr(base, k)),
                "fitted": v,
                "relative_sd": result.relative_sd[k],
                "identifiable": k not in result.unidentifiable,
            }
            for k, v in result.fitted.items()
        ],
        "unidentifiable": list(result.unidentifiable),
        "rms_start": result.rms_start,
        "rms": result.rms,
        "rms_units": _STREAM_UNITS,
    }


def _print_fit(report: dict[str, Any], out: Path) -> None:
    from orchestrator.console.number_format import num
    from orchestrator.console.table_fit import Column, print_table
    from orchestrator.console.terminal import say

    columns = [
        Column("parameter", 0, "left"),
        Column("base", 1),
        Column("fitted", 0),
        Column("sd (%)", 0),
        Column("identifiable", 0, "left"),
    ]
    cells = [
        [
            p["name"],
            num(p["base"], 4),
            num(p["fitted"], 4) if p["identifiable"] else "(base kept)",
            num(100 * p["relative_sd"], 2),
            "yes" if p["identifiable"] else "no",
        ]
        for p in report["parameters"]
    ]
    title = f"twin fit: {report['recordings']} trials, {report['evaluations']} evaluations"
    print_table(table_console(), title, columns, cells, min_columns=3)
    for stream, unit in _STREAM_UNITS.items():
        before, after = num(report["rms_start"][stream], 3), num(report["rms"][stream], 3)
        say(f"rms {stream} residual: {before} -> {after} {unit}")
    say(f"wrote {out}")
