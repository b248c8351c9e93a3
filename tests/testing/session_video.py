"""A recording session filmed by the synthetic camera, from the twin's own truth.

The video is rendered by estimators/video/render.py (not the labeller) from the shape the
twin really had: each wave on its stretch of the camera's timeline, after a rest the
labeller is not told, and the sync LED lit for the share of each frame's exposure its
flagged samples took. ``tentacle label`` must find each wave's clock offset from the LED
alone; the true offset of wave w is minus its camera start, which :func:`film` returns.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from estimators.video.calibration import calibration_from_dict
from estimators.video.render import RenderOptions, render_affine_frames

LED_PX, LED_RADIUS = (40.0, 40.0), 5.0
Array = NDArray[np.float64]


@dataclass(frozen=True)
class FilmedWave:
    """One wave's truth on the device's clock (seconds from its sample 0)."""

    shape_t_s: Array  # when the shape below was the tentacle's
    q: Array  # (n, 2) the affine curvature
    angle_t_s: Array
    angle_rad: Array  # the servo's actual angle
    flash_t_s: Array  # the samples the device flagged (the LED lit)
    duration_s: float  # the wave's recording, first sample to last plus one


def flashes(samples: int, every: int, rate_hz: float) -> Array:
    """The device times of samples 0, N, 2N, ... of a wave of ``samples`` samples."""
    return np.arange(0, samples, every) / rate_hz


def film(
    waves: list[FilmedWave],
    gaps_s: list[float],
    camera: dict[str, Any],
    out: Path,
    rate_hz: float,
    seed: int = 3,
    size: tuple[int, int] = (640, 360),
) -> list[float]:
    """Render the session to ``out`` (a folder of PNG frames, or an ``.mp4`` file), frames
    ``size`` pixels (width, height); each wave's camera start, in seconds."""
    fps = float(camera["fps"])
    starts, q_parts, angle_parts, lit_parts = [], [], [], []
    cursor = 0.0
    for wave, gap in zip(waves, gaps_s, strict=True):
        cursor += gap
        starts.append(cursor)
        t_cam = np.arange(math.ceil(cursor * fps), math.floor((cursor + wave.duration_s) * fps))
        t_dev = t_cam / fps - cursor
        q_parts.append(
            np.column_stack([np.interp(t_dev, wave.shape_t_s, wave.q[:, j]) for j in (0, 1)])
        )
        angle_parts.append(np.interp(t_dev, wave.angle_t_s, wave.angle_rad))
        lit_parts.append(cursor + wave.flash_t_s)
        cursor += wave.duration_s
    total = math.ceil((cursor + 0.3) * fps)
    q = np.zeros((total, 2))
    angle = np.zeros(total)
    for w, start in enumerate(starts):
        first = math.ceil(start * fps)
        q[first : first + len(q_parts[w])] = q_parts[w]
        angle[first : first + len(angle_parts[w])] = angle_parts[w]
    opt = RenderOptions(width_px=size[0], height_px=size[1], noise_sigma=1.0)
    frames = render_affine_frames(q, angle, calibration_from_dict(camera), opt, seed=seed)
    _write(frames, np.concatenate(lit_parts), out, fps, rate_hz)
    return starts


def _write(frames: Any, lit: Array, out: Path, fps: float, rate_hz: float) -> None:
    video = None
    if out.suffix == ".mp4":
        height, width = frames[0].shape[:2]
        video = cv2.VideoWriter(str(out), cv2.VideoWriter.fourcc(*"mp4v"), fps, (width, height))
        assert video.isOpened(), f"OpenCV cannot write {out}"
    else:
        out.mkdir()
    centre, radius = (int(LED_PX[0]), int(LED_PX[1])), int(LED_RADIUS)
    for k, frame in enumerate(frames):
        # The share of frame k's exposure (centred on k/fps) that the LED was lit.
        share = np.sum(np.abs(lit - k / fps) <= 0.5 / fps) * (1.0 / rate_hz) * fps
        level = int(30 + 225 * min(1.0, 4 * share))
        cv2.circle(frame, centre, radius + 2, (30, 30, 30), -1)
        cv2.circle(frame, centre, radius, (level,) * 3, -1)
        if video is not None:
            video.write(frame)
        else:
            cv2.imwrite(str(out / f"f{k:05d}.png"), frame)
    if video is not None:
        video.release()
