"""Fitted models drawn over the frames, for checking by eye (the paper's Fig. 4).

The measured centerline (mean of the boundaries) in green, the affine-curvature fit in red,
the cubic in blue, all mapped back to pixels through the calibration; flagged frames carry
their reason in red text instead of fits. ``write_strip`` tiles frames into one PNG;
``write_video`` writes an overlay video.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from estimators import shape
from estimators.video.calibration import CameraCalibration
from estimators.video.images import uint8_image
from estimators.video.pipeline import Labels

GREEN, RED, BLUE = (0, 200, 0), (0, 0, 230), (230, 90, 0)


def draw_overlay(
    frame: NDArray[np.uint8], calibration: CameraCalibration, labels: Labels, i: int
) -> NDArray[np.uint8]:
    """A BGR copy of ``frame`` with row ``i`` of ``labels`` drawn on it."""
    img = frame if frame.ndim == 3 else uint8_image(cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR))
    img = img.copy()
    thick = max(1, img.shape[1] // 640)

    def poly(points_lab: NDArray[np.float64], colour: tuple[int, int, int], width: int) -> None:
        px = calibration.lab_to_px(points_lab)
        if np.all(np.isfinite(px)):
            pts = np.rint(px * 16).astype(np.int32).reshape(-1, 1, 2)
            cv2.polylines(img, [pts], False, colour, width, cv2.LINE_AA, 4)

    reason = labels.reasons[i]
    measured = labels.centerline_lab[i]
    if np.all(np.isfinite(measured)):
        poly(measured, GREEN, 3 * thick)  # wide underneath, so the fits on top stay visible
    if not reason:
        s = np.linspace(0.0, 1.0, 60)
        angle = labels.base_angle_rad[i]
        poly(shape.affine_centerline(labels.q[i], s, labels.length_m, angle), RED, 2 * thick)
        poly(shape.polynomial_centerline(labels.poly_c[i], s, labels.length_m, angle), BLUE, thick)
        text = f"#{labels.frame_index[i]}  q1={labels.q[i, 0]:+.2f} q2={labels.q[i, 1]:+.2f}"
        colour = (20, 20, 20)
    else:
        text = f"#{labels.frame_index[i]}  flagged: {reason}"
        colour = RED
    scale = img.shape[1] / 1280.0
    cv2.putText(
        img,
        text,
        (int(12 * scale), int(40 * scale)),
        cv2.FONT_HERSHEY_SIMPLEX,
        1.0 * scale,
        colour,
        max(1, int(2 * scale)),
        cv2.LINE_AA,
    )
    return img


def write_strip(
    images: Sequence[NDArray[np.uint8]], path: str | Path, columns: int = 4, tile_width: int = 480
) -> Path:
    """Tile overlay images into one PNG, ``columns`` per row, each ``tile_width`` wide."""
    if not images:
        raise ValueError("images: nothing to write")
    tiles = []
    for im in images:
        h, w = im.shape[:2]
        tiles.append(
            cv2.resize(
                im, (tile_width, max(1, round(h * tile_width / w))), interpolation=cv2.INTER_AREA
            )
        )
    blank = np.zeros_like(tiles[0])
    rows = []
    for r in range(0, len(tiles), columns):
        row = tiles[r : r + columns]
        row += [blank] * (columns - len(row)) if len(tiles) > columns else []
        rows.append(cv2.hconcat(row))
    path = Path(path)
    if not cv2.imwrite(str(path), cv2.vconcat(rows)):
        raise ValueError(f"{path}: cannot write image")
    return path


def write_video(images: Iterable[NDArray[np.uint8]], path: str | Path, fps: float) -> Path:
    """Write overlay images as a video (codec mp4v for .mp4, MJPG otherwise)."""
    path = Path(path)
    fourcc = cv2.VideoWriter.fourcc(*("mp4v" if path.suffix.lower() == ".mp4" else "MJPG"))
    writer: cv2.VideoWriter | None = None
    try:
        for im in images:
            if writer is None:
                writer = cv2.VideoWriter(str(path), fourcc, fps, (im.shape[1], im.shape[0]))
                if not writer.isOpened():
                    raise ValueError(f"{path}: OpenCV cannot write this video")
            writer.write(im)
    finally:
        if writer is not None:
            writer.release()
    if writer is None:
        raise ValueError("images: nothing to write")
    return path
