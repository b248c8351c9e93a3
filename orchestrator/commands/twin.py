"""``tentacle twin``: the digital twin's true metrics on a grid, and training recordings.

``tentacle twin sweep --material dragonskin --amplitudes 10 20 30 --ratios 0.1:1.5:0.05``
prints the noise-free truth (TWI, tip deflection, thrust) at each (f/f0, A); ``--plot`` draws
the paper's Fig. 5 from it. ``tentacle twin dataset --material dragonskin --duration 100
--seed N --out FILE`` writes a training recording (``--test``: the 40 s test recording).
``tentacle twin fit`` (orchestrator/commands/twin_fit.py) fits a preset file to stored trials.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated, Any

import typer

from orchestrator.commands.figure_options import DpiOption, FormatOption, WidthOption
from orchestrator.commands.twin_fit import fit
from orchestrator.console.terminal import stderr_console, table_console
from orchestrator.errors import UserInputError

app = typer.Typer(help="The digital twin: true metrics on a grid, and training recordings.")

_MATERIALS = ("dragonskin", "ecoflex")


def _check_material(material: str, option: str = "--material") -> str:
    from drivers.sim.preset_file import is_preset_file, load_preset_file

    if is_preset_file(material):
        try:
            load_preset_file(material)
        except ValueError as exc:
            raise UserInputError(f"{option}: {exc}") from None
        return material
    if material not in _MATERIALS:
        raise UserInputError(
            f"--material: must be one of {', '.join(_MATERIALS)}, got {material!r}"
        )
    return material


def parse_ratios(text: str) -> list[float]:
    """``start:stop:step`` (inclusive of stop) or a comma-separated list of f/f0 ratios."""
    try:
        if ":" in text:
            parts = [float(p) for p in text.split(":")]
            if len(parts) != 3:
                raise ValueError
            start, stop, step = parts
            if not (step > 0 and stop >= start > 0):
                raise UserInputError(
                    f"--ratios {text!r}: need 0 < start <= stop and step > 0 (start:stop:step)"
                )
            n = math.floor((stop - start) / step + 1e-9) + 1
            values = [round(start + i * step, 10) for i in range(n)]
        else:
            values = [float(p) for p in text.split(",") if p.strip()]
    except ValueError:
        raise UserInputError(
            f"--ratios {text!r}: expected start:stop:step (e.g. 0.1:1.5:0.05) or a list 0.2,0.4"
        ) from None
    if not values or not all(math.isfinite(v) and v > 0 for v in values):
        raise UserInputError(f"--ratios {text!r}: ratios must be finite and > 0")
    if len(values) > 2000:
        raise UserInputError(f"--ratios {text!r}: {len(values)} points is too many (max 2000)")
    return values


def parse_amplitudes(first: str, extra: list[str]) -> list[float]:
    """Amplitudes in degrees: ``--amplitudes 10 20 30`` (or ``--amplitudes 10,20,30``)."""
    tokens = [p for chunk in (first, *extra) for p in chunk.split(",") if p.strip()]
    try:
        values = [float(p) for p in tokens]
    except ValueError:
        raise UserInputError(
            f"--amplitudes: expected numbers in degrees, got {' '.join(tokens)!r}"
        ) from None
    for v in values:
        if not (math.isfinite(v) and 0 < v <= 90):
            raise UserInputError(f"--amplitudes: each amplitude must be in (0, 90] deg, got {v:g}")
    return values


def twi_definition(field: str | None, frame: str | None) -> tuple[str, str]:
    """The TWI's field and frame: the options given, else the project's definition."""
    from estimators.metrics import DEFAULT_FIELD, DEFAULT_FRAME
    from estimators.types import METRIC_FIELDS

    field = DEFAULT_FIELD if field is None else field
    frame = DEFAULT_FRAME if frame is None else frame
    if field not in METRIC_FIELDS:
        raise UserInputError(
            f"--twi-field: must be one of {', '.join(METRIC_FIELDS)}, got {field!r}"
        )
    if frame not in ("lab", "root"):
        raise UserInputError(f"--twi-frame: must be lab or root, got {frame!r}")
    return field, frame


@app.command(context_settings={"allow_extra_args": True, "ignore_unknown_options": False})
def sweep(
    ctx: typer.Context,
    material: Annotated[
        str, typer.Option(help="Twin preset: dragonskin, ecoflex or a preset file (.yaml).")
    ] = "dragonskin",
    preset: Annotated[
        Path | None, typer.Option(help="A preset file (tentacle twin fit) instead of --material.")
    ] = None,
    amplitudes: Annotated[
        str, typer.Option(help="Amplitudes in degrees: --amplitudes 10 20 30.")
    ] = "10,20,30",
    ratios: Annotated[
        str, typer.Option(help="f/f0 grid: start:stop:step (inclusive) or a list.")
    ] = "0.1:1.5:0.05",
    warmup_cycles: Annotated[int, typer.Option(min=0, help="Cycles before measuring.")] = 3,
    measured_cycles: Annotated[int, typer.Option(min=1, help="Cycles measured.")] = 6,
    json_out: Annotated[bool, typer.Option("--json", help="Print one JSON document.")] = False,
    plot: Annotated[
        Path | None,
        typer.Option(help="Draw Fig. 5 (thrust, tip, TWI) to a .png, .pdf or .svg file."),
    ] = None,
    fmt: FormatOption = None,
    dpi: DpiOption = None,
    width: WidthOption = None,
    twi_field: Annotated[
        str | None,
        typer.Option(help="TWI of: displacement, angle or curvature (default: the project's)."),
    ] = None,
    twi_frame: Annotated[
        str | None, typer.Option(help="TWI in the lab or root frame (default: the project's).")
    ] = None,
) -> None:
    """True (noise-free) TWI, tip deflection and thrust of the twin on an (f/f0, A) grid.

    Values in --json are SI (``tip_deflection_rad``, ``amplitude_rad``); the table and the
    plot show angles in degrees.
    """
    if preset is not None:
        material = _check_material(str(preset), "--preset")
    _check_material(material)
    field, frame = twi_definition(twi_field, twi_frame)
    amps = parse_amplitudes(amplitudes, list(ctx.args))
    grid = parse_ratios(ratios)
    options = None
    if plot is not None:
        from orchestrator.reports.figure_style import figure_options, format_of_path

        options = figure_options(format_of_path(plot, fmt), dpi, width)
        if not plot.parent.exists():
            raise UserInputError(f"--plot {plot}: folder {plot.parent} does not exist")
    f0, rows = _sweep_rows(material, field, frame, amps, grid, warmup_cycles, measured_cycles)
    if plot is not None and options is not None:
        plot_fig5(rows, material, f0, plot, options, twi_label=f"TWI ({frame}-frame {field})")
    if json_out:
        doc = {"material": material, "f0_hz": f0, "twi_field": field, "twi_frame": frame}
        typer.echo(json.dumps({**doc, "units": _SWEEP_UNITS, "rows": rows}))
        return
    _print_sweep(material, f0, field, frame, rows)


_SWEEP_UNITS = {
    "frequency_hz": "Hz",
    "ratio": "f/f0",
    "amplitude_rad": "rad",
    "twi": "1 (dimensionless)",
    "tip_deflection_rad": "rad",
    "thrust_mean_n": "N",
    "servo_amplitude_rad": "rad",
}


def _sweep_rows(
    material: str,
    field: str,
    frame: str,
    amps: list[float],
    grid: list[float],
    warmup_cycles: int,
    measured_cycles: int,
) -> tuple[float, list[dict[str, Any]]]:
    """(f0, one SI row per (A, f/f0)) of the twin's noise-free truth, with a progress bar."""
    from rich.progress import Progress

    from drivers.sim.twin import Twin
    from drivers.sim.twin_metrics import twi_key

    key = twi_key(field, frame, "affine")
    twin = Twin.from_preset(material)
    f0 = twin.params.f0_hz
    rows: list[dict[str, Any]] = []
    with Progress(console=stderr_console(), transient=True) as progress:
        task = progress.add_task(f"sweeping {material}", total=len(amps) * len(grid))
        for amp in amps:
            for ratio in grid:
                m = twin.true_metrics(
                    ratio * f0,
                    math.radians(amp),
                    warmup_cycles=warmup_cycles,
                    measured_cycles=measured_cycles,
                )
                rows.append(
                    {
                        "frequency_hz": ratio * f0,
                        "ratio": ratio,
                        "amplitude_rad": math.radians(amp),
                        "twi": m[key],
                        "tip_deflection_rad": m["tip_deflection"],
                        "thrust_mean_n": m["thrust_mean"],
                        "servo_amplitude_rad": m["servo_amplitude_rad"],
                    }
                )
                progress.advance(task)
    return f0, rows


def _print_sweep(
    material: str, f0: float, field: str, frame: str, rows: list[dict[str, Any]]
) -> None:
    """The sweep as a table that fits the terminal, angles in degrees."""
    from orchestrator.console.number_format import num
    from orchestrator.console.table_fit import Column, print_table
    from orchestrator.metric_registry import AMPLITUDE, FREQUENCY, RATIO, THRUST, TIP_DEFLECTION

    columns = [
        Column(FREQUENCY.header, 0),
        Column(RATIO.header, 1),
        Column(AMPLITUDE.header, 0),
        Column("TWI", 0),
        Column(TIP_DEFLECTION.header, 0),
        Column(THRUST.header, 0),
        Column("servo A (deg)", 2),
    ]
    cells = [
        [
            num(r["frequency_hz"]),
            num(r["ratio"], 3),
            num(math.degrees(r["amplitude_rad"]), 3),
            num(r["twi"], 3),
            num(TIP_DEFLECTION.to_display(r["tip_deflection_rad"])),
            num(r["thrust_mean_n"], 3),
            num(math.degrees(r["servo_amplitude_rad"]), 3),
        ]
        for r in rows
    ]
    title = f"twin sweep: {material} (f0 = {num(f0)} Hz; TWI of the {frame} {field})"
    print_table(table_console(), title, columns, cells)


def plot_fig5(
    rows: list[dict[str, Any]],
    material: str,
    f0_hz: float,
    path: Path,
    options: Any = None,
    twi_label: str = "TWI",
) -> None:
    """The paper's Fig. 5 a-c from the twin's truth to ``path`` (``sweep_figure``)."""
    from orchestrator.reports.figure_style import FigureOptions, save

    opts = options or FigureOptions()
    save(sweep_figure(rows, material, f0_hz, opts, twi_label), path, opts)


def sweep_figure(
    rows: list[dict[str, Any]], material: str, f0_hz: float, options: Any, twi_label: str = "TWI"
) -> Any:
    """Fig. 5 a-c from the twin's truth: a line per amplitude (noise-free, so nothing to
    smooth), angles in degrees, f/f0 with f0 on the axis, panel letters."""
    from orchestrator.reports.figure_style import pyplot, suptitle
    from orchestrator.reports.figures import draw_fig5, label_fig5, panels, shared_legend

    series = []
    for amp in sorted({r["amplitude_rad"] for r in rows}):
        sel = [r for r in rows if r["amplitude_rad"] == amp]
        series.append(
            {
                "label": f"A = {math.degrees(amp):.3g} deg",
                "style": "line",
                "ratio": [r["ratio"] for r in sel],
                "thrust_n": [r["thrust_mean_n"] for r in sel],
                "tip_deflection_deg": [math.degrees(r["tip_deflection_rad"]) for r in sel],
                "twi": [r["twi"] for r in sel],
            }
        )
    fig, axes = panels(pyplot(), options, 3)
    shared_legend(fig, draw_fig5(axes, series))
    label_fig5(axes, f0_hz, twi_label)
    suptitle(fig, f"the {material} twin's noise-free truth")
    return fig


@app.command()
def dataset(
    out: Annotated[Path, typer.Option(help="Dataset file to write (.npz).")],
    material: Annotated[
        str, typer.Option(help="Twin preset: dragonskin, ecoflex or a preset file (.yaml).")
    ] = "dragonskin",
    duration: Annotated[
        float | None, typer.Option(help="Seconds to record (default 100, or 40 with --test).")
    ] = None,
    seed: Annotated[int, typer.Option(min=0, help="Seed of the recording.")] = 0,
    test: Annotated[
        bool, typer.Option("--test", help="The test recording (40 s, own streams).")
    ] = False,
    sample_rate: Annotated[float, typer.Option(help="Sensor rate, Hz.")] = 1000.0,
    camera_fps: Annotated[float, typer.Option(help="Camera frame rate of the labels.")] = 60.0,
    json_out: Annotated[bool, typer.Option("--json", help="Print a JSON summary.")] = False,
) -> None:
    """Write a training (or --test) recording made the paper's way on the twin."""
    _check_material(material)
    seconds = (40.0 if test else 100.0) if duration is None else duration
    if not (math.isfinite(seconds) and 1.0 <= seconds <= 7200.0):
        raise UserInputError(f"--duration: must be between 1 and 7200 s, got {seconds:g}")
    if not (math.isfinite(sample_rate) and 10.0 <= sample_rate <= 20000.0):
        raise UserInputError(f"--sample-rate: must be between 10 and 20000 Hz, got {sample_rate:g}")
    if not (math.isfinite(camera_fps) and 0 < camera_fps <= sample_rate):
        raise UserInputError(f"--camera-fps: must be in (0, sample rate], got {camera_fps:g}")
    if not out.parent.exists():
        raise UserInputError(f"--out {out}: folder {out.parent} does not exist")

    from drivers.sim.dataset import make_training_dataset
    from estimators.dataset import save_dataset

    err = stderr_console()
    with err.status(f"simulating {seconds:g} s on the {material} twin"):
        ds = make_training_dataset(
            material,
            seconds,
            seed,
            sample_rate_hz=sample_rate,
            camera_fps=camera_fps,
            kind="test" if test else "train",
        )
        path = save_dataset(ds, out)
    summary = {
        "path": str(path),
        "material": material,
        "kind": "test" if test else "train",
        "seed": seed,
        "duration_s": ds.duration_s,
        "samples": int(ds.sensor_t_s.size),
        "frames": int(ds.label_t_s.size),
        "content_hash": ds.content_hash(),
    }
    if json_out:
        typer.echo(json.dumps(summary))
    else:
        err.print(f"wrote {path} ({summary['samples']} samples, {summary['frames']} frames)")


app.command()(fit)
