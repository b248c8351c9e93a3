"""The body over time: lateral displacement fields and the tip, from either shape model.

``coords`` holds one row per time step (``q`` for the affine model, ``c`` for the cubic);
``frame="lab"`` rotates each shape by its servo base angle, ``frame="root"`` ignores it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from estimators.shape.affine import _affine_xy
from estimators.shape.inputs import (
    Frame,
    Model,
    _broadcast_angle,
    _check_coords,
    _check_q,
    as_finite,
    check_length,
)
from estimators.shape.polynomial import _poly_xy


def _centerline(
    coords: ArrayLike,
    length: float,
    model: str,
    s: NDArray[np.float64],
    frame: str,
    base_angle: ArrayLike,
) -> NDArray[np.float64]:
    if model not in ("affine", "polynomial"):
        raise ValueError(f"model must be 'affine' or 'polynomial', got {model!r}")
    if frame not in ("root", "lab"):
        raise ValueError(f"frame must be 'root' or 'lab', got {frame!r}")
    width = 2 if model == "affine" else 3
    arr = _check_q(coords) if model == "affine" else _check_coords("c", coords, 3)
    if arr.ndim != 2:
        raise ValueError(f"coords must be (t, {width}) (one row per time step), got {arr.shape}")
    length_m = check_length(length)
    angle = _broadcast_angle(base_angle, arr.shape[:1])
    if frame == "root":
        angle = np.zeros_like(angle)
    if model == "affine":
        return _affine_xy(arr, s, length_m, angle)
    return _poly_xy(arr, s, length_m, angle)


def lateral_displacement(
    coords: ArrayLike,
    length: float,
    model: Model = "affine",
    n_points: int = 50,
    frame: Frame = "root",
    base_angle: ArrayLike = 0.0,
) -> NDArray[np.float64]:
    """The body's x coordinate (m) at ``n_points`` equally spaced arc lengths, ``(t, n_points)``.

    ``coords`` is ``(t, 2)`` q or ``(t, 3)`` c per time step. ``frame="lab"`` rotates each
    shape by its ``base_angle`` (rad, scalar or ``(t,)``); ``frame="root"`` ignores it.
    """
    if int(n_points) != n_points or n_points < 2:
        raise ValueError(
            f"n_points must be an integer >= 2 (points along the body), got {n_points!r}"
        )
    s = np.linspace(0.0, 1.0, int(n_points))
    return _centerline(coords, length, model, s, frame, base_angle)[..., 0]


def tip_positions(
    coords: ArrayLike,
    length: float,
    model: Model = "affine",
    frame: Frame = "root",
    base_angle: ArrayLike = 0.0,
) -> NDArray[np.float64]:
    """Tip (x, y) in m over time, ``(t, 2)``, in the chosen frame."""
    return _centerline(coords, length, model, np.ones(1), frame, base_angle)[:, 0, :]


def tip_range(tip_x: ArrayLike) -> float:
    """Peak-to-peak excursion (m) of the tip's x over the samples given."""
    x = as_finite("tip_x", tip_x, ndim=1)
    if x.size < 2:
        raise ValueError(f"tip_x needs at least two samples, got {x.size}")
    return float(np.ptp(x))
