"""The cubic shape model ``x(y) = c1*y + c2*y**2 + c3*y**3`` (root frame, the paper's fit).

Points are placed at arc length ``s*L`` along the curve (the tip at arc length ``L``, not at
``y = L``): the arc length is integrated with Gauss-Legendre panels and inverted by a
safeguarded Newton iteration.
"""

from __future__ import annotations

import numpy as np
from numpy.polynomial.legendre import leggauss
from numpy.typing import ArrayLike, NDArray

from estimators.shape.inputs import _broadcast_angle, _check_coords, _check_s, _rotate, check_length

# Gauss-Legendre rule on [0, 1] for the cubic's arc length integral.
_x8, _w8 = leggauss(8)
_ARC_NODES, _ARC_WEIGHTS = (_x8 + 1.0) / 2.0, _w8 / 2.0

_ARC_PANELS_PER_BODY = 32  # at least this many 8-point panels along the whole body: the
# integrand sqrt(1 + x'(y)^2) is smooth, but its complex branch points come close to the
# real axis for strongly bent curves, so panels stay short.


def _poly_arc_length(c: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
    """Arc length from the base to each ``y`` of the cubic ``c`` (c: (F, 3), y: (F, n)).

    Integrated piece by piece between consecutive y (signed, so any order is correct;
    ascending y keeps the pieces short) with Gauss-Legendre panels, then summed.
    """
    panels = max(1, -(-_ARC_PANELS_PER_BODY // y.shape[1]))
    frac = ((np.arange(panels)[:, None] + _ARC_NODES[None, :]) / panels).ravel()
    wfrac = np.tile(_ARC_WEIGHTS / panels, panels)
    edges = np.concatenate((np.zeros((y.shape[0], 1)), y), axis=1)
    h = np.diff(edges, axis=1)
    u = edges[:, :-1, None] + h[..., None] * frac  # (F, n, k)
    slope = c[:, 0, None, None] + u * (2.0 * c[:, 1, None, None] + 3.0 * c[:, 2, None, None] * u)
    return np.cumsum(h * (np.sqrt(1.0 + slope * slope) @ wfrac), axis=1)


def _poly_slope(c: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
    return c[:, 0, None] + y * (2.0 * c[:, 1, None] + 3.0 * c[:, 2, None] * y)


def _poly_y_at_arc(c: NDArray[np.float64], arc: NDArray[np.float64]) -> NDArray[np.float64]:
    """The ``y`` at which the cubic's arc length from the base equals ``arc`` (F, n).

    Safeguarded Newton: S(y) is increasing with S' >= 1, so the root lies in [0, arc];
    a Newton step that leaves the bracket is replaced by bisection.
    """
    lo = np.zeros_like(arc)
    hi = arc.copy()
    y = arc / np.sqrt(1.0 + c[:, 0, None] ** 2)  # exact for a straight line
    tol = 1e-14 * float(arc.max(initial=0.0))
    for _ in range(60):
        f = _poly_arc_length(c, y) - arc
        lo = np.where(f < 0.0, y, lo)
        hi = np.where(f > 0.0, y, hi)
        y_new = y - f / np.sqrt(1.0 + _poly_slope(c, y) ** 2)
        outside = (y_new < lo) | (y_new > hi)
        y_new = np.where(outside, 0.5 * (lo + hi), y_new)
        done = np.abs(y_new - y) <= tol
        y = y_new
        if np.all(done):
            break
    return y


def _poly_xy(
    c: NDArray[np.float64], s: NDArray[np.float64], length: float, angle: NDArray[np.float64]
) -> NDArray[np.float64]:
    lead = c.shape[:-1]
    flat = c.reshape(-1, 3)
    order = np.argsort(s, kind="stable")
    arc = np.broadcast_to(s[order] * length, (flat.shape[0], s.size))
    y = np.empty_like(arc)
    y[:, order] = _poly_y_at_arc(flat, arc)
    x = y * (flat[:, 0, None] + y * (flat[:, 1, None] + flat[:, 2, None] * y))
    pts = np.stack((x, y), axis=-1).reshape((*lead, s.size, 2))
    return _rotate(pts, angle) if np.any(angle) else pts


def polynomial_centerline(
    c: ArrayLike, s: ArrayLike, length: float, base_angle: ArrayLike = 0.0
) -> NDArray[np.float64]:
    """Centerline points ``(..., len(s), 2)`` of the cubic ``x(y) = c1 y + c2 y^2 + c3 y^3``.

    ``c`` is ``(..., 3)`` (c1 dimensionless, c2 in 1/m, c3 in 1/m^2) in the root frame; the
    points lie at arc length ``s*length`` along the curve from the base, then are rotated
    counter-clockwise by ``base_angle`` (rad; scalar or one per leading index) into the lab.
    """
    c_arr = _check_coords("c", c, 3)
    s_arr = _check_s(s)
    length_m = check_length(length)
    angle = _broadcast_angle(base_angle, c_arr.shape[:-1])
    return _poly_xy(c_arr, s_arr, length_m, angle)


def polynomial_tip(c: ArrayLike, length: float, base_angle: ArrayLike = 0.0) -> NDArray[np.float64]:
    """Tip position ``(..., 2)`` of the cubic: the point at arc length ``length``."""
    return polynomial_centerline(c, np.ones(1), length, base_angle)[..., 0, :]
