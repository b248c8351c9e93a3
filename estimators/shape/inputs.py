"""Input checks of the shape package, and the rotation between the root and the lab frame.

Every public function of ``estimators.shape`` validates its arguments here, so a bad array
is a ValueError naming the argument and what is wrong with it (``estimators.metrics`` and
``estimators.fields`` use the same checks).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

Model = Literal["affine", "polynomial"]
Frame = Literal["root", "lab"]


def as_finite(name: str, value: ArrayLike, ndim: int | None = None) -> NDArray[np.float64]:
    """``value`` as a float array, or ValueError naming ``name`` (NaN/inf, wrong ndim)."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be numeric: {exc}") from exc
    if ndim is not None and arr.ndim != ndim:
        raise ValueError(f"{name} must be {ndim}-D, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.count_nonzero(~np.isfinite(arr)))
        raise ValueError(f"{name} holds {bad} NaN or infinite value(s)")
    return arr


def check_length(length: float, name: str = "length") -> float:
    """A positive finite length in metres, or ValueError."""
    try:
        value = float(length)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a number in metres, got {length!r}") from exc
    if not np.isfinite(value) or value <= 0.0:
        raise ValueError(f"{name} must be a finite length > 0 m, got {length!r}")
    return value


def _check_s(s: ArrayLike) -> NDArray[np.float64]:
    s_arr = as_finite("s", s)
    if s_arr.ndim != 1:
        raise ValueError(
            f"s must be 1-D (normalised arc length positions), got shape {s_arr.shape}"
        )
    if s_arr.size and (s_arr.min() < 0.0 or s_arr.max() > 1.0):
        raise ValueError("s must lie in [0, 1] (normalised arc length)")
    return s_arr


def _check_coords(name: str, value: ArrayLike, width: int) -> NDArray[np.float64]:
    arr = as_finite(name, value)
    if arr.ndim < 1 or arr.shape[-1] != width:
        raise ValueError(f"{name} must have a last dimension of {width}, got shape {arr.shape}")
    return arr


_MAX_Q_RAD = 1e4  # far beyond any body (|q| ~ 10 is a tight curl); bounds the work per frame


def _check_q(value: ArrayLike, name: str = "q") -> NDArray[np.float64]:
    q = _check_coords(name, value, 2)
    if q.size and float(np.max(np.abs(q))) > _MAX_Q_RAD:
        raise ValueError(f"{name} holds |q| > {_MAX_Q_RAD:g} rad: not a tentacle's curvature")
    return q


def _broadcast_angle(base_angle: ArrayLike, lead: tuple[int, ...]) -> NDArray[np.float64]:
    """``base_angle`` (scalar or one per leading index) broadcast to the leading shape."""
    angle = as_finite("base_angle", base_angle)
    try:
        return np.broadcast_to(angle, lead).astype(np.float64)
    except ValueError as exc:
        raise ValueError(
            f"base_angle must be a scalar or match the leading shape {lead}, got {angle.shape}"
        ) from exc


def _rotate(points: NDArray[np.float64], angle: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotate ``(..., n, 2)`` points counter-clockwise by ``angle`` (shape ``(...)``), in rad."""
    c = np.cos(angle)[..., None]
    s = np.sin(angle)[..., None]
    x, y = points[..., 0], points[..., 1]
    return np.stack((c * x - s * y, s * x + c * y), axis=-1)


def _check_points(
    points: ArrayLike, length: float, base_angle: ArrayLike | None
) -> tuple[NDArray[np.float64], bool, float]:
    """Validated root-frame points as (t, n, 2), whether the input was a single frame, L."""
    pts = as_finite("points", points)
    if pts.ndim not in (2, 3) or pts.shape[-1] != 2:
        raise ValueError(f"points must be (n, 2) or (t, n, 2), got shape {pts.shape}")
    if pts.shape[-2] < 2:
        raise ValueError(f"points needs at least two points along the body, got {pts.shape[-2]}")
    length_m = check_length(length)
    single = pts.ndim == 2
    pts3 = pts[None] if single else pts
    if base_angle is not None:
        angle = _broadcast_angle(base_angle, pts3.shape[:1])
        pts3 = _rotate(pts3, -angle)  # lab -> root
    return pts3, single, length_m
