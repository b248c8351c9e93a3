"""Labels plus the sensor recording to a training dataset, through the clock sync.

``label_recording`` runs the whole labelling: extract outlines, measure the base angle in
the video, synchronise it with the recording's servo angle (or use a sync event), fit both
shape models in the root frame reached by the *servo's* angle (accurate and independent of
the outline; the video's mean bias, the camera's mounting error, is added back), and
return an ``estimators.dataset.ShapeDataset``.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from estimators.dataset import MATERIALS, ShapeDataset
from estimators.video.calibration import CameraCalibration
from estimators.video.led_sync import (
    device_flash_times,
    flash_frames,
    led_brightness,
    offset_from_flashes,
)
from estimators.video.pipeline import (
    Extraction,
    LabelOptions,
    Labels,
    extract,
    fit,
    refine_base_angle,
)
from estimators.video.sensors import SensorRecording
from estimators.video.sync import SyncResult, offset_from_angles, offset_from_event

BaseAngleSource = Literal["recording", "video"]


@dataclass(frozen=True)
class LabelRun:
    dataset: ShapeDataset
    labels: Labels
    sync: SyncResult
    extraction: Extraction


def servo_angle_on_frames(
    labels_t_cam_s: NDArray[np.float64], recording: SensorRecording, sync: SyncResult
) -> NDArray[np.float64]:
    """The servo's measured angle at each frame (NaN for frames outside the recording)."""
    t = sync.to_device(labels_t_cam_s)
    angle = np.interp(t, recording.t_s, recording.measured_angle_rad)
    angle[(t < recording.t_s[0]) | (t > recording.t_s[-1])] = np.nan
    return angle


def sync_angles(
    extraction: Extraction, length_m: float, max_frames: int = 600
) -> NDArray[np.float64]:
    """Refined root angles of up to ``max_frames`` valid frames, evenly spread; NaN elsewhere.

    The refinement costs three batched fits per frame; a few hundred frames already pin
    the clock offset far below a frame, so long videos refine a subsample.
    """
    if max_frames < 10:
        raise ValueError(f"max_frames must be >= 10, got {max_frames!r}")
    angle = np.full(len(extraction.reasons), np.nan)
    ok = np.flatnonzero(extraction.valid)
    pick = ok[:: max(1, int(np.ceil(ok.size / max_frames)))]
    if pick.size:
        angle[pick] = refine_base_angle(
            extraction.centerline_lab[pick], extraction.video_base_angle_rad[pick], length_m
        )
    return angle


def _json_float(x: float) -> float | None:
    """NaN is not JSON: None instead."""
    return float(x) if np.isfinite(x) else None


def build_dataset(
    labels: Labels,
    recording: SensorRecording,
    sync: SyncResult,
    camera_fps: float,
    material: str = "other",
    provenance: dict[str, Any] | None = None,
) -> ShapeDataset:
    """The dataset: pressures on the sensor clock, labels of the frames the recording covers."""
    if material not in MATERIALS:
        raise ValueError(f"material must be one of {', '.join(MATERIALS)}, got {material!r}")
    t = sync.to_device(labels.t_cam_s)
    inside = (t >= recording.t_s[0]) & (t <= recording.t_s[-1])
    if not np.any(inside):
        raise ValueError(
            f"no frame falls within the recording after synchronisation (offset "
            f"{sync.offset_s:.4f} s, frames {t[0]:.3f}..{t[-1]:.3f} s on the device clock, "
            f"recording {recording.t_s[0]:.3f}..{recording.t_s[-1]:.3f} s)"
        )
    valid = labels.valid[inside]
    prov = {
        "generator": "tentacle label",
        "sync": {
            "method": sync.method,
            "offset_s": sync.offset_s,
            "correlation": _json_float(sync.correlation),
            "angle_bias_rad": sync.angle_bias_rad,
        },
        "first_frame": int(labels.frame_index[inside][0]),
        "summary": labels.summary(),
        **(provenance or {}),
    }
    return ShapeDataset(
        sensor_t_s=recording.t_s,
        pressure_kpa=recording.pressure_kpa,
        base_angle_rad=recording.measured_angle_rad,
        label_t_s=t[inside],
        label_q=labels.q[inside],
        label_poly_c=labels.poly_c[inside],
        label_valid=valid,
        length_m=labels.length_m,
        material=material,
        sample_rate_hz=recording.sample_rate_hz,
        camera_fps=float(camera_fps),
        channels=recording.channels,
        provenance=prov,
    )


def _led_watched(
    frames: Iterable[NDArray[np.uint8]], calibration: CameraCalibration, out: list[float]
) -> Iterator[NDArray[np.uint8]]:
    """The frames, passed on as they come, the LED spot's brightness noted in ``out``."""
    assert calibration.sync_led_px is not None
    for frame in frames:
        out.append(led_brightness(frame, calibration.sync_led_px, calibration.sync_led_radius_px))
        yield frame


def label_recording(
    frames: Iterable[NDArray[np.uint8]],
    calibration: CameraCalibration,
    recording: SensorRecording,
    fps: float,
    options: LabelOptions | None = None,
    sync_event: tuple[int, float] | None = None,
    max_offset_s: float | None = None,
    base_angle_source: BaseAngleSource = "recording",
    material: str = "other",
    provenance: dict[str, Any] | None = None,
) -> LabelRun:
    """Frames + recording -> dataset. ``sync_event`` = (frame index, device time in s)."""
    if base_angle_source not in ("recording", "video"):
        raise ValueError(
            f"base_angle_source must be 'recording' or 'video', got {base_angle_source!r}"
        )
    opt = options or LabelOptions()
    by_led = sync_event is None and calibration.sync_led_px is not None
    if by_led and recording.sync_on is None:
        raise ValueError(
            "the calibration names sync_led_px but the recording has no sync flags "
            "(record it with tentacle rig record, sync_every > 0)"
        )
    led: list[float] = []
    ext = extract(_led_watched(frames, calibration, led) if by_led else frames, calibration, opt)
    video_angle = sync_angles(ext, calibration.length_m, opt.sync_frames)
    t_cam = ext.frame_index / float(fps)
    if sync_event is not None:
        sync = offset_from_event(sync_event[0], fps, sync_event[1])
    elif by_led:
        assert recording.sync_on is not None
        sync = offset_from_flashes(
            flash_frames(led), fps, device_flash_times(recording.t_s, recording.sync_on)
        )
    else:
        sync = offset_from_angles(
            t_cam, video_angle, recording.t_s, recording.measured_angle_rad, max_offset_s
        )
    if base_angle_source == "recording":
        servo = servo_angle_on_frames(t_cam, recording, sync)
        both = np.isfinite(video_angle) & np.isfinite(servo)
        # The camera's frame is turned from the servo's zero by a constant: add it back.
        bias = float(np.median(video_angle[both] - servo[both])) if both.any() else 0.0
        # Frames outside the recording get no servo angle (flagged no_base_angle by fit);
        # build_dataset drops them.
        labels = fit(ext, calibration.length_m, fps, opt, base_angle_rad=servo + bias)
    else:
        labels = fit(ext, calibration.length_m, fps, opt)
    dataset = build_dataset(labels, recording, sync, fps, material, provenance)
    return LabelRun(dataset=dataset, labels=labels, sync=sync, extraction=ext)
