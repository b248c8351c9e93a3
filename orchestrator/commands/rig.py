"""``tentacle rig``: the rig's calibrations, measured on the rig (docs/firmware.md, section 3).

``tentacle rig calibrate PORT`` walks the steps (pressure zero and noise, servo
potentiometer, the tentacle's f0, load-cell tare and scale), each alone with ``--step``,
and writes the results to one calibration file keyed by the rig's IDENTIFY, with the date
and the raw data beside it (``.npz``). ``--yes`` asks nothing (CI, scripts). No torch here.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import typer

from orchestrator.console.terminal import say, stderr_console, table_console
from orchestrator.errors import RunFailed, UserInputError

app = typer.Typer(help="The rig: calibrate it through its own firmware.")

STEPS = ("pressure", "servo", "f0", "load")
DEFAULT_FILE = Path("rig-calibration.yaml")
SIMULATORS = ("sim://", "simavr://")


def _steps(chosen: list[str] | None) -> list[str]:
    chosen = chosen or list(STEPS)
    unknown = [s for s in chosen if s not in STEPS]
    if unknown:
        raise UserInputError(
            f"--step: {', '.join(repr(s) for s in unknown)} is not a step; "
            f"choose from {', '.join(STEPS)}"
        )
    return [s for s in STEPS if s in chosen]  # in the walk's order


def _pot_counts(text: str | None) -> tuple[int, int] | None:
    if text is None:
        return None
    try:
        low, high = (int(v) for v in text.split(","))
    except ValueError:
        raise UserInputError(
            f"--pot-counts {text!r}: expected MINUS90,PLUS90 (config.h's counts, e.g. 102,921)"
        ) from None
    if not 0 <= low < high:
        raise UserInputError(f"--pot-counts {text!r}: need 0 <= MINUS90 < PLUS90")
    return low, high


def _run_step(rig: Any, step: str, opts: dict[str, Any], announce: Callable[[str], None]) -> Any:
    from drivers import rig_calibrate as rc

    if step == "pressure":
        return rc.pressure_step(rig, announce)
    if step == "servo":
        result = rc.servo_step(rig, announce)
        if opts["pot_counts"] is not None:
            v = result.values
            v["pot_counts_suggested"] = list(
                rc.pot_counts(v["gain"], v["offset_deg"], *opts["pot_counts"])
            )
        return result
    if step == "f0":
        return rc.f0_step(rig, announce)
    if opts["mass_g"] is None:
        return rc.load_from_thrust(rig, announce)
    return rc.load_from_mass(rig, opts["mass_g"], announce, opts["ready"])


def _walk(port: str, steps: list[str], opts: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
    """Open the rig (ADC width from IDENTIFY), run each step; (identity, results)."""
    from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

    from drivers.errors import RigError
    from drivers.rig import SerialRig
    from drivers.rig_settings import RigSettings

    settings = RigSettings(stall_timeout_s=0.5, stall_abort_s=2.0)
    try:
        rig = SerialRig(port, settings=settings)
    except RigError as exc:
        raise UserInputError(f"PORT: cannot open the rig at {port!r}: {exc}") from None
    results: dict[str, Any] = {}
    console = stderr_console()
    columns = (SpinnerColumn(), TextColumn("{task.description}"), TimeElapsedColumn())
    try:
        with rig, Progress(*columns, console=console, transient=True) as progress:
            for step in steps:
                if not opts["yes"] and not typer.confirm(f"calibrate {step} now?", default=True):
                    continue
                task = progress.add_task(step)

                def announce(text: str, task: Any = task) -> None:
                    progress.update(task, description=text)
                    if not console.is_terminal:
                        say(text)

                results[step] = _run_step(rig, step, opts, announce)
                progress.remove_task(task)
            return rig.identity, results
    except ValueError as exc:
        raise UserInputError(str(exc)) from None
    except RigError as exc:
        raise RunFailed(f"rig {port}: {type(exc).__name__}: {exc}") from None


@app.command()
def calibrate(
    port: Annotated[str, typer.Argument(help="The rig's port: /dev/ttyACM0, sim://dragonskin")],
    step: Annotated[
        list[str] | None,
        typer.Option("--step", help=f"Only this step (repeatable): {', '.join(STEPS)}."),
    ] = None,
    yes: Annotated[bool, typer.Option("--yes", help="Ask nothing (scripts, CI).")] = False,
    mass_g: Annotated[
        float | None,
        typer.Option("--mass-g", help="The known mass hung on the load cell, grams."),
    ] = None,
    pot_counts: Annotated[
        str | None,
        typer.Option(
            "--pot-counts", help="config.h's POT_COUNTS_MINUS90,PLUS90: suggest corrected ones."
        ),
    ] = None,
    file: Annotated[
        Path, typer.Option("--file", help="The calibration file (YAML; raw data beside it).")
    ] = DEFAULT_FILE,
    json_out: Annotated[bool, typer.Option("--json", help="Print one JSON document.")] = False,
) -> None:
    """Measure the rig's calibrations and write them to the calibration file.

    The load cell's scale comes from --mass-g (TARE without, then with the mass). A
    simulator hangs no mass: without --mass-g it is scaled by the thrust it computes.
    """
    from orchestrator import calibration_file

    steps = _steps(step)
    if mass_g is not None and port.startswith(SIMULATORS):
        raise UserInputError(
            "--mass-g: the simulator models no hung mass; leave it out to scale the load cell "
            "by the simulator's computed thrust"
        )
    if "load" in steps and mass_g is None and not port.startswith(SIMULATORS):
        if yes:
            raise UserInputError("--mass-g: needed for the load step with --yes on a real rig")
        mass_g = typer.prompt("known mass to hang on the load cell (g)", type=float)
    try:
        calibration_file.read(file)  # a damaged file is refused before the rig moves
    except ValueError as exc:
        raise UserInputError(f"--file: {exc}") from None

    def ready() -> None:
        if not yes:
            typer.prompt("hang the mass, then press Enter", default="", show_default=False)

    opts = {"yes": yes, "mass_g": mass_g, "pot_counts": _pot_counts(pot_counts), "ready": ready}
    ident, results = _walk(port, steps, opts)
    key = calibration_file.identity_key(ident)
    values = {k: r.values for k, r in results.items()}
    raw = {name: arr for r in results.values() for name, arr in r.raw.items()}
    calibration_file.write(file, key, port, values, raw)
    if json_out:
        typer.echo(json.dumps({"identity": key, "file": str(file), "steps": values}))
        return
    _print(key, file, values)


def _print(key: str, file: Path, values: dict[str, dict[str, Any]]) -> None:
    from orchestrator.console.table_fit import Column, print_table

    rows = []
    for step, v in values.items():
        for name, value in v.items():
            if isinstance(value, list) and len(value) > 3:
                continue  # the per-point data are in the file
            rows.append([step, name, str(value)])
    columns = [Column("step", justify="left"), Column("value", justify="left"), Column("", 1)]
    print_table(table_console(), f"calibration of {key}", columns, rows)
    say(f"written to {file} (raw data: {file.with_suffix('.npz')})")


@app.command()
def ports(
    json_out: Annotated[bool, typer.Option("--json", help="Print one JSON document.")] = False,
) -> None:
    """List the serial ports this machine sees, with the usb:SERIAL name to put in rig.port.

    A rig named by its USB serial number (``port: usb:SERIAL``) is found again when a replug
    or a reboot gives it another device name (docs/quickstart-real-rig.md).

    Example:

      tentacle rig ports
    """
    from drivers.usb_port import serial_ports
    from orchestrator.console.table_fit import Column, print_table

    seen = serial_ports()
    if json_out:
        typer.echo(json.dumps([{**vars(s), "usb_name": s.usb_name} for s in seen]))
        return
    if not seen:
        say("no serial ports seen (is the board plugged in and its driver loaded?)")
        return
    columns = [
        Column("device", justify="left"),
        Column("port: (campaign file)", justify="left"),
        Column("description", justify="left"),
    ]
    rows = [[s.device, s.usb_name or "(no serial number)", s.description] for s in seen]
    print_table(table_console(), "serial ports", columns, rows)


@app.command()
def record(
    plan: Annotated[Path, typer.Argument(help="the session's plan (YAML: waves or random)")],
    out: Annotated[Path, typer.Option("--out", help="the session folder to write")],
    port: Annotated[
        str, typer.Option("--port", help="the rig: /dev/ttyACM0, usb:SERIAL, sim://dragonskin")
    ],
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="write into a non-empty folder")
    ] = False,
    json_out: Annotated[bool, typer.Option("--json", help="Print one JSON document.")] = False,
) -> None:
    """Record a training session: the plan's waves with the sync LED flashing, for labelling.

    Example:

      tentacle rig record session-plan.yaml --port usb:A10K7QX2 --out session-1/

    Then film it (the LED in view) and: tentacle label take.mp4 --calibration camera.yaml
    --recording session-1/ --out labels-1/ ; tentacle estimator train labels-1/*.npz ...
    """
    from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

    from orchestrator.commands.rig_record import record_session

    console = stderr_console()
    columns = (SpinnerColumn(), TextColumn("{task.description}"), TimeElapsedColumn())
    with Progress(*columns, console=console, transient=True) as progress:
        task = progress.add_task("opening the rig")

        def announce(text: str) -> None:
            progress.update(task, description=text)
            if not console.is_terminal:
                say(text)

        document = record_session(port, plan, out, announce, overwrite=overwrite)
    if json_out:
        typer.echo(json.dumps(document))
        return
    waves = document["waves"]
    bad = [w["index"] for w in waves if not w["valid"]]
    say(f"recorded {len(waves)} waves into {out}" + (f"; invalid: {bad}" if bad else ""))
