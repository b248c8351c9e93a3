"""Camera calibration for video labelling: where the root is, the scale, the hanging direction.

A calibration file (YAML or JSON; JSON is read by the same ``yaml.safe_load``) says:

- ``root_px: [u, v]``: the root (clamp exit) of the tentacle in the image, pixels
  (u to the right, v down, origin at the top-left pixel's corner as OpenCV draws).
- the scale of the pitching plane, either ``mm_per_px`` or ``scale: {points_px: [[u1, v1],
  [u2, v2]], distance_mm: D}`` (two marked points a known distance apart, or a ruler's ends).
- ``hangs``: which way the tentacle hangs at rest in the image, ``down`` (default), ``up``,
  ``left``, ``right``, or ``hang_angle_deg`` (0 = down, positive turning toward +u).
- ``mirror``: false (default) if the image shows the paper's frame turned so that the rest
  direction points along ``hangs`` (for ``down``: lab +x is image left); true if the camera
  looks from the other side of the plane.
- optional ``length_mm`` (default 220), ``fps`` (required for a folder of images),
  ``roi_px: [u0, v0, width, height]``, ``background``: an image of the empty tank (a path
  relative to the calibration file), ``threshold``: a fixed 0..255 threshold instead of Otsu,
  ``polarity``: ``dark`` (tentacle darker than the water, default) or ``light``.

Inside, everything is SI: ``m_per_px`` and unit vectors of the lab axes in pixel space.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from estimators.video.images import uint8_image

_HANGS = {"down": 0.0, "right": 90.0, "up": 180.0, "left": -90.0}


class _ScaleSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")
    points_px: tuple[tuple[float, float], tuple[float, float]]
    distance_mm: float = Field(gt=0)


class _CalibrationFile(BaseModel):
    """The file's schema; pydantic names the field at fault in its error."""

    model_config = ConfigDict(extra="forbid")
    root_px: tuple[float, float]
    mm_per_px: float | None = Field(default=None, gt=0)
    scale: _ScaleSpec | None = None
    hangs: Literal["down", "up", "left", "right"] | None = None
    hang_angle_deg: float | None = None
    mirror: bool = False
    length_mm: float = Field(default=220.0, gt=0)
    fps: float | None = Field(default=None, gt=0)
    roi_px: tuple[int, int, int, int] | None = None
    background: str | None = None
    threshold: int | None = Field(default=None, ge=0, le=255)
    polarity: Literal["dark", "light"] = "dark"
    sync_led_px: tuple[float, float] | None = None  # the rig's sync LED in the picture
    sync_led_radius_px: float = Field(default=6.0, gt=0, le=200)

    @model_validator(mode="after")
    def _one_scale_one_direction(self) -> _CalibrationFile:
        if (self.mm_per_px is None) == (self.scale is None):
            raise ValueError("give exactly one of 'mm_per_px' or 'scale'")
        if self.hangs is not None and self.hang_angle_deg is not None:
            raise ValueError("give at most one of 'hangs' or 'hang_angle_deg'")
        if self.scale is not None:
            (u1, v1), (u2, v2) = self.scale.points_px
            if math.hypot(u2 - u1, v2 - v1) < 1.0:
                raise ValueError("scale.points_px must be at least one pixel apart")
        if self.roi_px is not None and (self.roi_px[2] <= 0 or self.roi_px[3] <= 0):
            raise ValueError("roi_px width and height must be > 0")
        return self


@dataclass(frozen=True)
class CameraCalibration:
    """Pixel <-> lab-frame mapping of the pitching plane (SI inside)."""

    root_px: tuple[float, float]
    m_per_px: float
    hang_angle_rad: float = 0.0  # 0: the tentacle hangs toward +v (image down)
    mirror: bool = False
    length_m: float = 0.22
    fps: float | None = None
    roi_px: tuple[int, int, int, int] | None = None
    background: NDArray[np.uint8] | None = None  # grayscale image of the empty tank
    threshold: int | None = None  # None: Otsu
    polarity: Literal["dark", "light"] = "dark"
    # Where the firmware's sync LED is seen (pixels): the flashes put the frames on the
    # device clock (estimators/video/led_sync.py).
    sync_led_px: tuple[float, float] | None = None
    sync_led_radius_px: float = 6.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.m_per_px) and self.m_per_px > 0):
            raise ValueError(f"m_per_px must be finite and > 0, got {self.m_per_px!r}")
        if not (math.isfinite(self.length_m) and self.length_m > 0):
            raise ValueError(f"length_m must be finite and > 0, got {self.length_m!r}")
        if not all(math.isfinite(c) for c in self.root_px):
            raise ValueError(f"root_px must be finite, got {self.root_px!r}")
        if self.fps is not None and not self.fps > 0:
            raise ValueError(f"fps must be > 0, got {self.fps!r}")

    @property
    def ey_px(self) -> NDArray[np.float64]:
        """Unit vector of lab +y (the rest direction) in pixel coordinates (u, v)."""
        a = self.hang_angle_rad
        return np.array([math.sin(a), math.cos(a)])

    @property
    def ex_px(self) -> NDArray[np.float64]:
        """Unit vector of lab +x in pixel coordinates: +y turned a quarter turn (or mirrored)."""
        ey = self.ey_px
        ex = np.array([-ey[1], ey[0]])
        return -ex if self.mirror else ex

    def px_to_lab(self, px: ArrayLike) -> NDArray[np.float64]:
        """Pixel coordinates (..., 2) -> lab-frame metres (..., 2) with the root at the origin."""
        d = (np.asarray(px, dtype=np.float64) - np.asarray(self.root_px)) * self.m_per_px
        return np.stack([d @ self.ex_px, d @ self.ey_px], axis=-1)

    def lab_to_px(self, xy: ArrayLike) -> NDArray[np.float64]:
        """Lab-frame metres (..., 2) -> pixel coordinates (..., 2)."""
        xy = np.asarray(xy, dtype=np.float64)
        d = xy[..., :1] * self.ex_px + xy[..., 1:2] * self.ey_px
        return d / self.m_per_px + np.asarray(self.root_px)


def _format_validation(exc: ValidationError) -> str:
    parts = []
    for err in exc.errors():
        where = ".".join(str(p) for p in err["loc"]) or "(top level)"
        parts.append(f"{where}: {err['msg']}")
    return "; ".join(parts)


def calibration_from_dict(data: Any, base_dir: Path | None = None) -> CameraCalibration:
    """Validate a parsed calibration mapping; ValueError names the field at fault."""
    if not isinstance(data, dict):
        raise ValueError("calibration must be a mapping of fields (root_px, mm_per_px, ...)")
    try:
        spec = _CalibrationFile.model_validate(data)
    except ValidationError as exc:
        raise ValueError(_format_validation(exc)) from None
    if spec.mm_per_px is not None:
        m_per_px = spec.mm_per_px * 1e-3
    else:
        assert spec.scale is not None
        (u1, v1), (u2, v2) = spec.scale.points_px
        m_per_px = spec.scale.distance_mm * 1e-3 / math.hypot(u2 - u1, v2 - v1)
    if spec.hang_angle_deg is not None:
        hang = math.radians(spec.hang_angle_deg)
    else:
        hang = math.radians(_HANGS[spec.hangs or "down"])
    background = None
    if spec.background is not None:
        import cv2

        bg_path = Path(spec.background)
        if not bg_path.is_absolute() and base_dir is not None:
            bg_path = base_dir / bg_path
        read = cv2.imread(str(bg_path), cv2.IMREAD_GRAYSCALE)
        if read is None:
            raise ValueError(f"background: cannot read image {bg_path}")
        background = uint8_image(read)
    return CameraCalibration(
        root_px=spec.root_px,
        m_per_px=m_per_px,
        hang_angle_rad=hang,
        mirror=spec.mirror,
        length_m=spec.length_mm * 1e-3,
        fps=spec.fps,
        roi_px=spec.roi_px,
        background=background,
        threshold=spec.threshold,
        polarity=spec.polarity,
        sync_led_px=spec.sync_led_px,
        sync_led_radius_px=spec.sync_led_radius_px,
    )


def load_calibration(path: str | Path) -> CameraCalibration:
    """Read a YAML/JSON calibration file; ValueError says which file and field are wrong."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such calibration file")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ValueError(f"{path}: not valid YAML/JSON ({exc})") from None
    try:
        return calibration_from_dict(data, base_dir=path.parent)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
