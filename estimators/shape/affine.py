"""The affine-curvature shape model: ``c(s) = q1 + q2*s`` (the paper's equations (1)-(3)).

Centerline points and the tip from ``q = (q1, q2)`` in rad, integrated by the compiled
kernel in ``estimators.shape.kernel``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from estimators.shape.inputs import _broadcast_angle, _check_q, _check_s, check_length
from estimators.shape.kernel import _affine_points


def _affine_xy(
    q: NDArray[np.float64], s: NDArray[np.float64], length: float, angle: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Core of affine_centerline on validated input: q (..., 2), s (n,), angle (...)."""
    lead = q.shape[:-1]
    flat_q = q.reshape(-1, 2)
    (pts,) = _affine_points(flat_q[:, 0], flat_q[:, 1], angle.reshape(-1), s, length)
    return pts.reshape((*lead, s.size, 2))


def affine_centerline(
    q: ArrayLike, s: ArrayLike, length: float, base_angle: ArrayLike = 0.0
) -> NDArray[np.float64]:
    """Centerline points ``(..., len(s), 2)`` (x, y in m, lab frame) of the affine model.

    ``q`` is ``(..., 2)`` = (q1, q2) in rad; ``s`` normalised arc length positions in [0, 1]
    (any order); ``length`` the undeformed length L in m; ``base_angle`` in rad, a scalar
    or one per leading index of ``q`` (0 gives the root frame).
    """
    q_arr = _check_q(q)
    s_arr = _check_s(s)
    length_m = check_length(length)
    angle = _broadcast_angle(base_angle, q_arr.shape[:-1])
    return _affine_xy(q_arr, s_arr, length_m, angle)


def affine_tip(q: ArrayLike, length: float, base_angle: ArrayLike = 0.0) -> NDArray[np.float64]:
    """Tip position ``(..., 2)`` (x, y in m) of the affine model: the centerline at s = 1."""
    return affine_centerline(q, np.ones(1), length, base_angle)[..., 0, :]
