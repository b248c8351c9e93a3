"""Reading frames: a video file OpenCV can decode, or a folder of images in name order."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from estimators.video.images import uint8_image

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp")


@dataclass(frozen=True)
class FrameSource:
    """Where frames come from, how many and at what rate (None if the source does not say)."""

    path: Path
    count: int
    fps: float | None
    width_px: int
    height_px: int

    def frames(self, stop: int | None = None) -> Iterator[NDArray[np.uint8]]:
        """The frames in order (BGR or grayscale as stored), up to ``stop``."""
        limit = self.count if stop is None else min(stop, self.count)
        if self.path.is_dir():
            for f in _image_files(self.path)[:limit]:
                image = cv2.imread(str(f), cv2.IMREAD_UNCHANGED)
                if image is None:
                    raise ValueError(f"{f}: cannot read image")
                yield uint8_image(image)
            return
        cap = cv2.VideoCapture(str(self.path))
        try:
            for _ in range(limit):
                ok, frame = cap.read()
                if not ok:
                    return
                yield uint8_image(frame)
        finally:
            cap.release()


def _image_files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)


def open_frames(path: str | Path) -> FrameSource:
    """Open a video file or an image folder; ValueError if it holds no readable frames."""
    path = Path(path)
    if path.is_dir():
        files = _image_files(path)
        if not files:
            raise ValueError(f"{path}: folder holds no images ({', '.join(IMAGE_SUFFIXES)})")
        first = cv2.imread(str(files[0]), cv2.IMREAD_UNCHANGED)
        if first is None:
            raise ValueError(f"{files[0]}: cannot read image")
        return FrameSource(path, len(files), None, first.shape[1], first.shape[0])
    if not path.is_file():
        raise ValueError(f"{path}: no such video file or image folder")
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            raise ValueError(f"{path}: OpenCV cannot open this video")
        count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        fps = float(cap.get(cv2.CAP_PROP_FPS))
        width = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        height = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
    finally:
        cap.release()
    if count <= 0:
        raise ValueError(f"{path}: video has no frames")
    return FrameSource(path, count, fps if fps > 0 else None, width, height)
