"""The body's fields over time that a traveling wave index can decompose.

Three candidates, each ``(t, n_points)`` at ``n_points`` equally spaced normalised arc
lengths from the base (column 0) to the tip (last column):

- ``"displacement"``: the centerline's x (m), ``estimators.shape.lateral_displacement``;
- ``"angle"``: the tangent angle ``alpha(s, t)`` (rad, from +y, counter-clockwise), the
  affine-curvature model's natural variable: ``alpha = base + q1 s + q2 s^2 / 2``;
- ``"curvature"``: ``d alpha / d s`` over the normalised arc length (rad per body length):
  ``q1 + q2 s`` for the affine model. A rigid rotation does not change it, so it is the
  same in the lab and the root frame.

In the root frame (``alpha(0) = 0``, the paper's equation (2)) the angle ignores
``base_angle``; in the lab frame it adds it. Which field and frame the project's TWI uses
is ``estimators.metrics.DEFAULT_FIELD`` / ``DEFAULT_FRAME`` (docs/twin-calibration.md).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from estimators.shape import (
    Frame,
    Model,
    _broadcast_angle,
    _check_coords,
    _check_q,
    _poly_slope,
    _poly_y_at_arc,
    check_length,
    lateral_displacement,
)
from estimators.types import METRIC_FIELDS, MetricField


def _arc_grid(n_points: int) -> NDArray[np.float64]:
    if int(n_points) != n_points or n_points < 2:
        raise ValueError(
            f"n_points must be an integer >= 2 (points along the body), got {n_points!r}"
        )
    return np.linspace(0.0, 1.0, int(n_points))


def _coords(coords: ArrayLike, model: str) -> NDArray[np.float64]:
    if model not in ("affine", "polynomial"):
        raise ValueError(f"model must be 'affine' or 'polynomial', got {model!r}")
    width = 2 if model == "affine" else 3
    arr = _check_q(coords) if model == "affine" else _check_coords("c", coords, 3)
    if arr.ndim != 2:
        raise ValueError(f"coords must be (t, {width}) (one row per time step), got {arr.shape}")
    return arr


def _cubic_y(c: NDArray[np.float64], s: NDArray[np.float64], length: float) -> NDArray[np.float64]:
    """The cubic's y at arc lengths ``s * length`` for every frame, ``(t, len(s))``."""
    arc = np.broadcast_to(s * length, (c.shape[0], s.size))
    return _poly_y_at_arc(c, np.ascontiguousarray(arc))


def tangent_angle(
    coords: ArrayLike,
    length: float,
    model: Model = "affine",
    n_points: int = 50,
    frame: Frame = "root",
    base_angle: ArrayLike = 0.0,
) -> NDArray[np.float64]:
    """The tangent angle ``alpha`` (rad) at ``n_points`` equally spaced arc lengths, ``(t, n)``.

    Affine: ``q1 s + q2 s^2 / 2``. Cubic ``x(y)``: ``alpha = -atan(x'(y))`` at the ``y`` of
    each arc length (the tangent is ``(x', 1)``, and ``alpha`` turns +y toward -x).
    ``frame="lab"`` adds ``base_angle`` (scalar or ``(t,)``).
    """
    s = _arc_grid(n_points)
    if frame not in ("root", "lab"):
        raise ValueError(f"frame must be 'root' or 'lab', got {frame!r}")
    arr = _coords(coords, model)
    length_m = check_length(length)
    if model == "affine":
        alpha = arr[:, 0, None] * s + 0.5 * arr[:, 1, None] * s * s
    else:
        alpha = -np.arctan(_poly_slope(arr, _cubic_y(arr, s, length_m)))
    if frame == "lab":
        alpha = alpha + _broadcast_angle(base_angle, arr.shape[:1])[:, None]
    return alpha


def curvature(
    coords: ArrayLike, length: float, model: Model = "affine", n_points: int = 50
) -> NDArray[np.float64]:
    """``d alpha / d s`` over the normalised arc length (rad per body length), ``(t, n)``.

    Affine: ``q1 + q2 s``. Cubic: ``-L x'' / (1 + x'^2)^(3/2)`` at each arc length. The same
    in every frame (a rigid rotation bends nothing).
    """
    s = _arc_grid(n_points)
    arr = _coords(coords, model)
    length_m = check_length(length)
    if model == "affine":
        return arr[:, 0, None] + arr[:, 1, None] * s
    y = _cubic_y(arr, s, length_m)
    slope = _poly_slope(arr, y)
    second = 2.0 * arr[:, 1, None] + 6.0 * arr[:, 2, None] * y
    return -length_m * second / (1.0 + slope * slope) ** 1.5


def metric_field(
    coords: ArrayLike,
    length: float,
    model: Model,
    field: MetricField,
    n_points: int = 50,
    frame: Frame = "root",
    base_angle: ArrayLike = 0.0,
) -> NDArray[np.float64]:
    """The named field (``"displacement"``, ``"angle"`` or ``"curvature"``), ``(t, n)``."""
    if field == "displacement":
        return lateral_displacement(coords, length, model, n_points, frame, base_angle)
    if field == "angle":
        return tangent_angle(coords, length, model, n_points, frame, base_angle)
    if field == "curvature":
        if frame not in ("root", "lab"):
            raise ValueError(f"frame must be 'root' or 'lab', got {frame!r}")
        return curvature(coords, length, model, n_points)
    raise ValueError(f"field must be one of {', '.join(METRIC_FIELDS)}, got {field!r}")
