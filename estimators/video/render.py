"""A synthetic camera: the tentacle's silhouette rendered from a known centerline.

For tests and benchmarks of the labelling pipeline. The picture is what the paper's setup
films (a tank lit from behind, 60 fps, 30 cm away): a dark tapered body (24 mm at the root
to about 8 mm at the tip, rounded end) on a bright background, under uneven lighting
(a multiplicative gradient and vignette), optical blur, sensor noise, and optionally air
bubbles (dark rings with a bright centre, as backlit bubbles look). Drawing is OpenCV's
(anti-aliased polygon fill with sub-pixel vertices).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import lru_cache

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from estimators.video.calibration import CameraCalibration
from estimators.video.images import uint8_image

_SHIFT = 4  # fillPoly sub-pixel bits: vertices on a 1/16 pixel grid


@dataclass(frozen=True)
class Bubble:
    """An air bubble: centre and radius in full-resolution pixels."""

    u_px: float
    v_px: float
    radius_px: float


@dataclass(frozen=True)
class RenderOptions:
    width_px: int = 1280
    height_px: int = 720
    root_width_m: float = 0.024
    tip_width_m: float = 0.008
    background_level: float = 210.0  # gray level of the lit water
    body_level: float = 55.0  # gray level of the silicone body
    lighting_drop: float = 0.35  # fraction of light lost across the frame (gradient)
    vignette: float = 0.15  # extra fraction lost toward the corners
    blur_sigma_px: float = 1.5
    noise_sigma: float = 4.0  # gray levels of Gaussian sensor noise
    bubbles: tuple[Bubble, ...] = field(default_factory=tuple)


@lru_cache(maxsize=4)
def _lighting_cached(width: int, height: int, drop: float, vignette: float) -> NDArray[np.float32]:
    u = np.linspace(0.0, 1.0, width, dtype=np.float32)
    v = np.linspace(0.0, 1.0, height, dtype=np.float32)
    uu, vv = np.meshgrid(u, v)
    gradient = 1.0 - drop * (0.7 * uu + 0.3 * vv)
    r2 = (uu - 0.5) ** 2 + (vv - 0.5) ** 2
    light = (gradient * (1.0 - vignette * r2 / 0.5)).astype(np.float32)
    light.setflags(write=False)
    return light


def _lighting(opt: RenderOptions) -> NDArray[np.float32]:
    """Illumination (multiplicative) over the frame: a gradient and a vignette."""
    return _lighting_cached(opt.width_px, opt.height_px, opt.lighting_drop, opt.vignette)


def silhouette_polygon(
    centerline_lab: ArrayLike, calibration: CameraCalibration, options: RenderOptions
) -> NDArray[np.float64]:
    """Outline (k, 2) in pixels of a tapered body along ``centerline_lab`` (n, 2) metres.

    The body's rounded end is a half disc whose far edge lies at the centerline's end, so the
    silhouette is exactly as long as the centerline.
    """
    c = np.asarray(centerline_lab, dtype=np.float64)
    if c.ndim != 2 or c.shape[1] != 2 or len(c) < 3:
        raise ValueError(f"centerline_lab must have shape (n >= 3, 2), got {c.shape}")
    seg = np.linalg.norm(np.diff(c, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    length = s[-1]
    r_tip = 0.5 * options.tip_width_m
    # Cut the body where the end cap's centre goes.
    keep = s <= length - r_tip
    s_end = length - r_tip
    end = np.array([np.interp(s_end, s, c[:, 0]), np.interp(s_end, s, c[:, 1])])
    body = np.vstack([c[keep], end])
    sb = np.concatenate([s[keep], [s_end]])
    tangent = np.gradient(body, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    normal = np.column_stack([-tangent[:, 1], tangent[:, 0]])
    half = 0.5 * np.interp(sb / length, [0.0, 1.0], [options.root_width_m, options.tip_width_m])
    left = body + normal * half[:, None]
    right = body - normal * half[:, None]
    # Half disc around the end: from the left side, over the tip, to the right side.
    t_end, n_end = tangent[-1], normal[-1]
    phi = np.linspace(0.0, np.pi, 24)[1:-1]
    cap = end + r_tip * (np.cos(phi)[:, None] * n_end + np.sin(phi)[:, None] * t_end)
    outline = np.vstack([left, cap, right[::-1]])
    return calibration.lab_to_px(outline)


def render_frame(
    centerline_lab: ArrayLike,
    calibration: CameraCalibration,
    options: RenderOptions | None = None,
    rng: np.random.Generator | None = None,
) -> NDArray[np.uint8]:
    """A BGR frame (height, width, 3) of the tentacle along ``centerline_lab`` (metres, lab)."""
    opt = options or RenderOptions()
    rng = rng or np.random.default_rng(0)
    poly = silhouette_polygon(centerline_lab, calibration, opt)
    mask = np.zeros((opt.height_px, opt.width_px), np.uint8)
    # Pixel centres are at integer coordinates in OpenCV's drawing; so are ours.
    pts = np.rint(poly * (1 << _SHIFT)).astype(np.int32)
    cv2.fillPoly(mask, [pts], 255, lineType=cv2.LINE_AA, shift=_SHIFT)
    m = mask.astype(np.float32) / 255.0
    reflect = opt.background_level * (1.0 - m) + opt.body_level * m
    for b in opt.bubbles:
        centre = (round(b.u_px * 16), round(b.v_px * 16))
        ring = np.zeros_like(mask)
        cv2.circle(ring, centre, round(b.radius_px * 16), 255, -1, cv2.LINE_AA, _SHIFT)
        rm = ring.astype(np.float32) / 255.0
        reflect = reflect * (1.0 - rm) + 0.45 * opt.background_level * rm
        hl = np.zeros_like(mask)
        cv2.circle(hl, centre, round(0.45 * b.radius_px * 16), 255, -1, cv2.LINE_AA, _SHIFT)
        hm = hl.astype(np.float32) / 255.0
        reflect = reflect * (1.0 - hm) + 1.05 * opt.background_level * hm
    image = reflect * _lighting(opt)
    if opt.blur_sigma_px > 0:
        image = np.asarray(cv2.GaussianBlur(image, (0, 0), opt.blur_sigma_px), np.float32)
    if opt.noise_sigma > 0:
        image += opt.noise_sigma * rng.standard_normal(image.shape, dtype=np.float32)
    gray = np.clip(np.rint(image), 0, 255).astype(np.uint8)
    return uint8_image(cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR))


def render_affine_frames(
    q: ArrayLike,
    base_angle_rad: ArrayLike,
    calibration: CameraCalibration,
    options: RenderOptions | None = None,
    bubbles: dict[int, tuple[Bubble, ...]] | None = None,
    seed: int = 0,
    n_points: int = 200,
) -> list[NDArray[np.uint8]]:
    """Frames of the affine model ``q`` (m, 2) at lab base angles (m,), one per row.

    ``bubbles`` maps a frame index to the bubbles in that frame. The shape comes from
    ``estimators.shape.affine_centerline`` with the calibration's length.
    """
    from estimators.shape import affine_centerline

    q_arr = np.atleast_2d(np.asarray(q, dtype=np.float64))
    angle = np.broadcast_to(np.asarray(base_angle_rad, dtype=np.float64), q_arr.shape[:1])
    opt = options or RenderOptions()
    rng = np.random.default_rng(seed)
    s = np.linspace(0.0, 1.0, n_points)
    lines = affine_centerline(q_arr, s, calibration.length_m, angle)
    frames = []
    for i, line in enumerate(lines):
        extra = (bubbles or {}).get(i, ())
        frame_opt = replace(opt, bubbles=opt.bubbles + tuple(extra)) if extra else opt
        frames.append(render_frame(line, calibration, frame_opt, rng))
    return frames
