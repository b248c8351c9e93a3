"""``tentacle label VIDEO``: ground-truth shape labels from a video of the tentacle.

Frames -> outline -> centerline -> affine and cubic fits -> synchronised with the sensor
recording -> a shape dataset for ``tentacle estimator train``. See docs/labelling.md.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer

from orchestrator.errors import UserInputError

# `tentacle label VIDEO --options`: a group (the CLI loads `label` as one) whose callback is
# the command; interspersed arguments let the options follow VIDEO as users expect.
app = typer.Typer(
    help="Label a video of the tentacle: shape ground truth for estimator training.",
    no_args_is_help=True,
    add_completion=False,
    context_settings={"allow_interspersed_args": True},
    subcommand_metavar="",
)


def _parse_event(text: str | None) -> tuple[int, float] | None:
    if text is None:
        return None
    try:
        frame, t = text.split(":")
        return int(frame), float(t)
    except ValueError:
        raise UserInputError(
            f"--sync-event {text!r}: expected FRAME:DEVICE_TIME_S, e.g. 120:2.0335"
        ) from None


@app.callback(invoke_without_command=True)
def label(
    video: Annotated[Path, typer.Argument(help="Video file (any OpenCV reads) or image folder.")],
    calibration: Annotated[
        Path, typer.Option("--calibration", help="Camera calibration YAML/JSON file.")
    ],
    recording: Annotated[
        Path | None,
        typer.Option("--recording", help="Sensor recording .npz (t_s, pressure_kpa, ...)."),
    ] = None,
    out: Annotated[Path | None, typer.Option("--out", help="Dataset file to write (.npz).")] = None,
    preview: Annotated[
        int | None,
        typer.Option("--preview", help="Only overlay the first N frames (no dataset).", min=1),
    ] = None,
    overlay: Annotated[
        Path | None,
        typer.Option("--overlay", help="Overlay output: .png strip or .mp4/.avi video."),
    ] = None,
    fps: Annotated[
        float | None, typer.Option("--fps", help="Camera frame rate (overrides the file's).")
    ] = None,
    material: Annotated[str, typer.Option("--material", help="dragonskin|ecoflex|other")] = (
        "other"
    ),
    sync_event: Annotated[
        str | None,
        typer.Option("--sync-event", help="FRAME:DEVICE_TIME_S of an event both clocks saw."),
    ] = None,
    max_offset: Annotated[
        float | None, typer.Option("--max-offset", help="Bound on |clock offset|, s.")
    ] = None,
    base_angle: Annotated[
        str, typer.Option("--base-angle", help="Root angle from the 'recording' or 'video'.")
    ] = "recording",
    downscale: Annotated[
        int,
        typer.Option("--downscale", help="Process at 1/N resolution (1: slower, finer).", min=1),
    ] = 2,
    json_out: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
) -> None:
    """Label VIDEO and write the dataset (or, with --preview N, overlays of N frames)."""
    from estimators.video.pipeline import LabelOptions
    from estimators.video.segmentation import SegmentationOptions

    _check_choices(material, base_angle)
    event = _parse_event(sync_event)
    if preview is None and (recording is None or out is None):
        raise UserInputError("--recording and --out are required (unless --preview N is given)")
    cal, source, rate = _open_video(video, calibration, fps)
    opt = LabelOptions(segmentation=SegmentationOptions(downscale=downscale))
    if preview is not None:
        summary = _preview(source, cal, rate, opt, preview, overlay, video)
    elif recording is not None and recording.is_dir():
        assert out is not None
        summary = _label_session(
            source, cal, rate, opt, session=recording, out=out, video=video, material=material
        )
        _report_session(summary, json_out)
        return
    else:
        assert recording is not None and out is not None
        summary = _label_recording(
            source,
            cal,
            rate,
            opt,
            recording=recording,
            out=out,
            overlay=overlay,
            provenance={"video": str(video), "calibration": str(calibration)},
            sync_event=event,
            max_offset_s=max_offset,
            base_angle=base_angle,
            material=material,
        )
    _report(summary, json_out)


def _check_choices(material: str, base_angle: str) -> None:
    from estimators.dataset import MATERIALS

    if material not in MATERIALS:
        raise UserInputError(f"--material {material!r}: expected one of {', '.join(MATERIALS)}")
    if base_angle not in ("recording", "video"):
        raise UserInputError(f"--base-angle {base_angle!r}: expected 'recording' or 'video'")


def _open_video(video: Path, calibration: Path, fps: float | None) -> tuple[Any, Any, float]:
    """The camera calibration, the frame source and the frame rate (--fps, file, calibration)."""
    from estimators.video.calibration import load_calibration
    from estimators.video.frames import open_frames

    try:
        cal = load_calibration(calibration)
        source = open_frames(video)
    except ValueError as exc:
        raise UserInputError(str(exc)) from None
    rate = fps or source.fps or cal.fps
    if rate is None:
        raise UserInputError(
            f"{video}: the frame rate is unknown (an image folder): give --fps or 'fps' in "
            f"{calibration}"
        )
    return cal, source, float(rate)


def _label_recording(
    source: Any,
    cal: Any,
    rate: float,
    opt: Any,
    *,
    recording: Path,
    out: Path,
    overlay: Path | None,
    provenance: dict[str, str],
    sync_event: tuple[int, float] | None,
    max_offset_s: float | None,
    base_angle: str,
    material: str,
) -> dict[str, Any]:
    """Label the whole video against the sensor recording and write the dataset."""
    from estimators.dataset import save_dataset
    from estimators.video.assemble import label_recording
    from estimators.video.sensors import load_sensor_recording
    from orchestrator.console.terminal import stderr_console

    try:
        rec = load_sensor_recording(recording)
    except ValueError as exc:
        raise UserInputError(str(exc)) from None
    if rec.length_m is not None and abs(rec.length_m - cal.length_m) > 1e-3:
        stderr_console().print(
            f"warning: recording says length {rec.length_m * 1e3:.0f} mm, calibration "
            f"{cal.length_m * 1e3:.0f} mm; using the calibration's"
        )
    try:
        run = label_recording(
            source.frames(),
            cal,
            rec,
            rate,
            opt,
            sync_event=sync_event,
            max_offset_s=max_offset_s,
            base_angle_source=base_angle,  # type: ignore[arg-type]
            material=material,
            provenance=provenance,
        )
    except ValueError as exc:
        raise UserInputError(f"{provenance['video']}: {exc}") from None
    summary = _dataset_summary(run, save_dataset(run.dataset, out))
    if overlay is not None:
        _write_full_overlay(source, cal, run.labels, overlay, rate)
        summary["overlay"] = str(overlay)
    return summary


def _label_session(
    source: Any,
    cal: Any,
    rate: float,
    opt: Any,
    *,
    session: Path,
    out: Path,
    video: Path,
    material: str,
) -> dict[str, Any]:
    """Every wave of a ``tentacle rig record`` session from one video, by the sync LED."""
    if cal.sync_led_px is None:
        raise UserInputError(
            f"--recording {session}: a session is labelled by its sync LED; give sync_led_px "
            "(and sync_led_radius_px) in the calibration"
        )
    try:
        document = json.loads((session / "session.json").read_text(encoding="utf-8"))
        waves = [w["file"] for w in document["waves"]]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise UserInputError(f"--recording {session}: not a session folder ({exc})") from None
    out.mkdir(parents=True, exist_ok=True)
    summaries = []
    for file in waves:
        summary = _label_recording(
            source, cal, rate, opt,
            recording=session / file,
            out=out / file,
            overlay=None,
            provenance={"video": str(video), "session": str(session), "wave": file},
            sync_event=None,
            max_offset_s=None,
            base_angle="recording",
            material=material,
        )  # fmt: skip
        summaries.append({"wave": file, **summary})
    return {"session": str(session), "out": str(out), "waves": summaries}


def _report_session(summary: dict[str, Any], json_out: bool) -> None:
    from orchestrator.console.terminal import stderr_console

    if json_out:
        print(json.dumps(summary))
        return
    err = stderr_console()
    for wave in summary["waves"]:
        err.print(
            f"{wave['wave']}: {wave['labels_in_recording']} labels, clock offset "
            f"{wave['sync']['offset_s']:.4f} s ({wave['sync']['method']}) -> {wave['dataset']}"
        )


def _preview(
    source: Any, cal: Any, rate: float, opt: Any, n: int, overlay: Path | None, video: Path
) -> dict[str, Any]:
    """Label the first ``n`` frames and write their overlays (a .png strip or a video)."""
    from estimators.video import overlay as ov
    from estimators.video.pipeline import extract, fit

    try:
        frames = list(source.frames(stop=n))
        labels = fit(extract(frames, cal, opt), cal.length_m, rate, opt)
    except ValueError as exc:
        raise UserInputError(f"{video}: {exc}") from None
    images = [ov.draw_overlay(f, cal, labels, i) for i, f in enumerate(frames)]
    target = overlay or Path(f"{Path(video).stem}_preview.png")
    try:
        if target.suffix.lower() == ".png":
            ov.write_strip(images, target)
        else:
            ov.write_video(images, target, rate)
    except ValueError as exc:
        raise UserInputError(str(exc)) from None
    return {"preview": str(target), **labels.summary()}


def _dataset_summary(run: Any, path: Path) -> dict[str, Any]:
    """What a labelled recording became: the file, the clock sync, the labels."""
    return {
        "dataset": str(path),
        "sync": {
            "method": run.sync.method,
            "offset_s": run.sync.offset_s,
            "correlation": run.sync.correlation if run.sync.method != "event" else None,
        },
        "labels_in_recording": int(run.dataset.label_t_s.size),
        **run.labels.summary(),
    }


def _report(summary: dict[str, Any], json_out: bool) -> None:
    from orchestrator.console.terminal import stderr_console

    if json_out:
        print(json.dumps(summary))
        return
    err = stderr_console()
    err.print(
        f"{summary['frames']} frames: {summary['valid']} labelled, "
        f"{summary['flagged']} flagged {summary['by_reason']}"
    )
    for key in ("dataset", "preview", "overlay"):
        if key in summary:
            err.print(f"wrote {summary[key]}")


def _write_full_overlay(source: Any, cal: Any, labels: Any, target: Path, rate: float) -> None:
    """Overlay video of every frame, or a strip of 8 evenly spaced frames for a .png."""
    import numpy as np

    from estimators.video import overlay as ov

    try:
        if target.suffix.lower() == ".png":
            pick = set(np.linspace(0, len(labels.reasons) - 1, 8).round().astype(int).tolist())
            images = [
                ov.draw_overlay(f, cal, labels, i)
                for i, f in enumerate(source.frames())
                if i in pick
            ]
            ov.write_strip(images, target)
        else:
            images_iter = (
                ov.draw_overlay(f, cal, labels, i) for i, f in enumerate(source.frames())
            )
            ov.write_video(images_iter, target, rate)
    except ValueError as exc:
        raise UserInputError(str(exc)) from None
