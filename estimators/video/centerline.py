"""Centerline geometry: pixels to lab metres, arc-length resampling, base angle, root frame.

All functions are vectorised over frames (a leading axis), so a whole video's centerlines
are converted in a few array operations.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def polyline_length(points: ArrayLike) -> NDArray[np.float64]:
    """Length of polylines (..., n, 2) -> (...)."""
    p = np.asarray(points, dtype=np.float64)
    return np.linalg.norm(np.diff(p, axis=-2), axis=-1).sum(axis=-1)


def advancing_from_root(points: ArrayLike, skip_m: float = 0.0) -> NDArray[np.float64]:
    """Centerlines (t, n, 2) from the root (the origin), cleaned near it, origin in front.

    The mean of the two boundaries is unreliable for about a root width from the root: both
    boundaries first run along the root's cut face, at different paces, so their mean
    wanders sideways there. Points closer to the root than ``skip_m`` are dropped (the body
    is taken as straight from the origin to the first point beyond: a chord error of about
    skip * bend / 8), and so is any point that does not get farther from the root than every
    point before it. Dropped points are replaced by the last kept one: zero-length steps
    vanish in the arc-length resampling.
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 3 or p.shape[-1] != 2:
        raise ValueError(f"points must have shape (frames, n, 2), got {p.shape}")
    if not skip_m >= 0:
        raise ValueError(f"skip_m must be >= 0, got {skip_m!r}")
    t, n, _ = p.shape
    p = np.concatenate([np.zeros((t, 1, 2)), p], axis=1)
    dist = np.hypot(p[..., 0], p[..., 1])
    keep = (dist >= np.maximum.accumulate(dist, axis=1)) & (dist >= skip_m)
    keep[:, 0] = True
    idx = np.maximum.accumulate(np.where(keep, np.arange(n + 1), 0), axis=1)
    return np.take_along_axis(p, idx[..., None], axis=1)


def resample_arclength(points: ArrayLike, n_out: int) -> NDArray[np.float64]:
    """Resample polylines (t, n, 2) to ``n_out`` points equally spaced in arc length.

    The first and last points are kept. Frames are interpolated together: each frame's
    normalised arc length is offset by twice its index so one ``searchsorted`` serves all.
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 3 or p.shape[-1] != 2 or p.shape[1] < 2:
        raise ValueError(f"points must have shape (frames, n >= 2, 2), got {p.shape}")
    if n_out < 2:
        raise ValueError(f"n_out must be >= 2, got {n_out!r}")
    t, n, _ = p.shape
    seg = np.linalg.norm(np.diff(p, axis=1), axis=-1)
    s = np.concatenate([np.zeros((t, 1)), np.cumsum(seg, axis=1)], axis=1)
    total = s[:, -1:]
    if np.any(total <= 0):
        raise ValueError("points: a polyline has zero length")
    offset = 2.0 * np.arange(t)[:, None]
    s_flat = (s / total + offset).ravel()
    target = (np.linspace(0.0, 1.0, n_out)[None, :] + offset).ravel()
    idx = np.clip(np.searchsorted(s_flat, target, side="right") - 1, 0, t * n - 2)
    # Never interpolate across a frame boundary: the last target of a row sits on its end.
    row_end = (np.arange(t)[:, None] * n + n - 2).repeat(n_out, axis=1).ravel()
    idx = np.minimum(idx, row_end)
    s0, s1 = s_flat[idx], s_flat[idx + 1]
    w = np.where(s1 > s0, (target - s0) / np.where(s1 > s0, s1 - s0, 1.0), 0.0)
    flat = p.reshape(-1, 2)
    out = flat[idx] * (1.0 - w)[:, None] + flat[idx + 1] * w[:, None]
    return out.reshape(t, n_out, 2)


def base_angle(points: ArrayLike, fraction: float = 0.15) -> NDArray[np.float64]:
    """Lab-frame angle (rad) of the centerline's tangent at the root, per frame.

    ``points`` (t, n, 2) are equally spaced in arc length from the root. The angle follows the
    paper: tangent = (-sin alpha, cos alpha), so a body along +y has alpha = 0. x and y are
    fitted by quadratics in arc length over the first ``fraction`` of the body and the
    tangent is their slope at s = 0; the quadratic term absorbs the body's own curvature
    there, which a straight-line fit would mistake for base angle.
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 3 or p.shape[-1] != 2:
        raise ValueError(f"points must have shape (frames, n, 2), got {p.shape}")
    if not 0 < fraction <= 1:
        raise ValueError(f"fraction must be in (0, 1], got {fraction!r}")
    n = p.shape[1]
    k = max(4, int(np.ceil(fraction * (n - 1))) + 1)
    if k > n:
        raise ValueError(f"need at least 4 points along the body, got {n}")
    s = np.linspace(0.0, 1.0, n)[:k]
    design = np.column_stack([np.ones(k), s, s**2])
    pinv = np.linalg.pinv(design)  # the same for every frame: one matrix product for all
    coef = np.einsum("ck,tkd->tcd", pinv, p[:, :k, :])
    slope = coef[:, 1, :]
    return np.arctan2(-slope[:, 0], slope[:, 1])


def rotate(points: ArrayLike, angle_rad: ArrayLike) -> NDArray[np.float64]:
    """Rotate points (t, n, 2) about the origin by ``angle_rad`` (t,) counter-clockwise."""
    p = np.asarray(points, dtype=np.float64)
    a = np.asarray(angle_rad, dtype=np.float64)[:, None]
    c, s = np.cos(a), np.sin(a)
    x, y = p[..., 0], p[..., 1]
    return np.stack([c * x - s * y, s * x + c * y], axis=-1)


def to_root_frame(points_lab: ArrayLike, base_angle_rad: ArrayLike) -> NDArray[np.float64]:
    """Lab-frame centerlines (t, n, 2) -> the pitching root's own frame (alpha(0) = 0)."""
    return rotate(points_lab, -np.asarray(base_angle_rad, dtype=np.float64))
