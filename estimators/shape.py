"""Shape models of the tentacle's centerline: the affine-curvature model and the cubic.

Conventions (see docs/shape-and-metrics.md): SI units; the tentacle at rest lies along +y
from its root at the origin; positive curvature bends it toward -x. The *root frame* has
``alpha(0) = 0``; the *lab frame* is the root frame rotated counter-clockwise by the servo's
base angle (adding ``base_angle`` to ``alpha`` is the same rotation).

Affine curvature (the paper's equations (1)-(3)): ``c(s) = q1 + q2*s`` over the normalised
arc length ``s`` in [0, 1], ``alpha(s) = base_angle + q1*s + q2*s**2/2``,
``x(s) = -L int_0^s sin(alpha)``, ``y(s) = +L int_0^s cos(alpha)``. We integrate the complex
exponential ``exp(i*alpha)`` with composite Gauss-Legendre quadrature on panels short enough
that ``alpha`` turns by at most about a radian on each: exact to rounding for every ``q`` (the
Fresnel closed form loses digits as ``q2 -> 0``; quadrature does not care).

Cubic (the paper's polynomial fit): ``x(y) = c1*y + c2*y**2 + c3*y**3`` in the root frame,
``c1`` dimensionless, ``c2`` in 1/m, ``c3`` in 1/m**2; points are placed at arc length
``s*L`` along the curve (the tip is at arc length ``L``, not at ``y = L``).

This module imports only numpy and scipy (never torch): the twin and the metrics use it.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.polynomial.legendre import leggauss
from numpy.typing import ArrayLike, NDArray

Model = Literal["affine", "polynomial"]
Frame = Literal["root", "lab"]

# Gauss-Legendre rules on [0, 1]. The error of an m-point rule on a panel over which alpha
# turns by d radians is about (m!)^4 / ((2m+1) ((2m)!)^3) * d^(2m) of the panel's length:
# m=4 with d <= 0.25 gives ~1e-14, m=6 with d <= 1 gives ~2e-16.
_RULES: dict[int, tuple[NDArray[np.float64], NDArray[np.float64]]] = {}
for _m in (4, 6, 12):
    _x, _w = leggauss(_m)
    _RULES[_m] = ((_x + 1.0) / 2.0, _w / 2.0)
_SMALL_TURN_RAD = 0.25  # largest turn per panel for the 4-point rule
_PANEL_TURN_RAD = 1.0  # largest turn per panel for the 6-point rule
_CHUNK_NODES = 2_000_000  # quadrature nodes per chunk of frames (bounds memory to ~100 MB)


# --------------------------------------------------------------------------------------
# input checks shared with estimators.metrics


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


def _broadcast_angle(base_angle: ArrayLike, lead: tuple[int, ...]) -> NDArray[np.float64]:
    """``base_angle`` (scalar or one per leading index) broadcast to the leading shape."""
    angle = as_finite("base_angle", base_angle)
    try:
        return np.broadcast_to(angle, lead).astype(np.float64)
    except ValueError as exc:
        raise ValueError(
            f"base_angle must be a scalar or match the leading shape {lead}, got {angle.shape}"
        ) from exc


def rotate(points: NDArray[np.float64], angle: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotate ``(..., n, 2)`` points counter-clockwise by ``angle`` (shape ``(...)``), in rad."""
    c = np.cos(angle)[..., None]
    s = np.sin(angle)[..., None]
    x, y = points[..., 0], points[..., 1]
    return np.stack((c * x - s * y, s * x + c * y), axis=-1)


# --------------------------------------------------------------------------------------
# the affine-curvature model


def _affine_integrals(
    q1: NDArray[np.float64],
    q2: NDArray[np.float64],
    a0: NDArray[np.float64],
    s: NDArray[np.float64],
    jacobian: bool = False,
) -> tuple[NDArray[np.complex128], ...]:
    """``W0 = int_0^s exp(i alpha)``, and with ``jacobian`` its q1 and q2 derivatives.

    ``q1, q2, a0`` are ``(F,)``; ``s`` is ``(n,)`` or ``(F, n)`` and ascending along its last
    axis. Returns ``(F, n)`` complex arrays: ``W0``, and ``dW0/dq1 = int i v e^{i alpha}``,
    ``dW0/dq2 = int i v^2/2 e^{i alpha}``.
    """
    n_frames = q1.shape[0]
    s2 = np.broadcast_to(s, (n_frames, s.shape[-1]))
    edges = np.concatenate((np.zeros((n_frames, 1)), s2), axis=1)
    h = np.diff(edges, axis=1)  # (F, n) interval widths, >= 0
    kappa = q1[:, None] + q2[:, None] * edges  # curvature at the interval edges
    # alpha is quadratic, so |alpha'| = |kappa| peaks at an interval's edge.
    turn = np.maximum(np.abs(kappa[:, :-1]), np.abs(kappa[:, 1:])) * h
    max_turn = float(turn.max()) if turn.size else 0.0
    if max_turn <= _SMALL_TURN_RAD:
        m, panels = 4, 1
    else:
        m, panels = 6, max(1, int(np.ceil(max_turn / _PANEL_TURN_RAD)))
    nodes01, weights01 = _RULES[m]
    # Sub-panel nodes in units of the interval: (panels * m,)
    frac = ((np.arange(panels)[:, None] + nodes01[None, :]) / panels).ravel()
    wfrac = np.tile(weights01 / panels, panels)

    n_pts = s2.shape[1]
    chunk = max(1, _CHUNK_NODES // max(1, n_pts * frac.size))
    outs: list[list[NDArray[np.complex128]]] = [[], [], []] if jacobian else [[]]
    for lo in range(0, n_frames, chunk):
        sl = slice(lo, lo + chunk)
        t = edges[sl, :-1, None] + h[sl, :, None] * frac  # (f, n, k) node positions
        wt = h[sl, :, None] * wfrac  # (f, n, k) node weights
        alpha = a0[sl, None, None] + t * (q1[sl, None, None] + 0.5 * q2[sl, None, None] * t)
        e = np.exp(1j * alpha) * wt
        outs[0].append(np.cumsum(e.sum(axis=2), axis=1))
        if jacobian:
            te = 1j * t * e
            outs[1].append(np.cumsum(te.sum(axis=2), axis=1))
            outs[2].append(np.cumsum((0.5 * t * te).sum(axis=2), axis=1))
    return tuple(np.concatenate(o, axis=0) for o in outs)


def _affine_xy(
    q: NDArray[np.float64], s: NDArray[np.float64], length: float, angle: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Core of affine_centerline on validated input: q (..., 2), s (n,), angle (...)."""
    lead = q.shape[:-1]
    flat_q = q.reshape(-1, 2)
    order = np.argsort(s, kind="stable")
    (w,) = _affine_integrals(flat_q[:, 0], flat_q[:, 1], angle.reshape(-1), s[order])
    out = np.empty((flat_q.shape[0], s.size, 2))
    out[:, order, 0] = -length * w.imag
    out[:, order, 1] = length * w.real
    return out.reshape((*lead, s.size, 2))


def affine_centerline(
    q: ArrayLike, s: ArrayLike, length: float, base_angle: ArrayLike = 0.0
) -> NDArray[np.float64]:
    """Centerline points ``(..., len(s), 2)`` (x, y in m, lab frame) of the affine model.

    ``q`` is ``(..., 2)`` = (q1, q2) in rad; ``s`` normalised arc length positions in [0, 1]
    (any order); ``length`` the undeformed length L in m; ``base_angle`` in rad, a scalar
    or one per leading index of ``q`` (0 gives the root frame).
    """
    q_arr = _check_coords("q", q, 2)
    s_arr = _check_s(s)
    length_m = check_length(length)
    angle = _broadcast_angle(base_angle, q_arr.shape[:-1])
    return _affine_xy(q_arr, s_arr, length_m, angle)


def affine_tip(q: ArrayLike, length: float, base_angle: ArrayLike = 0.0) -> NDArray[np.float64]:
    """Tip position ``(..., 2)`` (x, y in m) of the affine model: the centerline at s = 1."""
    return affine_centerline(q, np.ones(1), length, base_angle)[..., 0, :]


# --------------------------------------------------------------------------------------
# the cubic model x(y) = c1 y + c2 y^2 + c3 y^3 (root frame)

_ARC_NODES, _ARC_WEIGHTS = _RULES[12]
_ARC_PANELS = 4  # panels of the 12-point rule on [0, y]: the integrand is smooth but can
# have complex branch points close to the real axis for strongly bent curves.


def _poly_arc_length(c: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
    """Arc length from the base to ``y`` of the cubic ``c`` (c: (F, 3), y: (F, n))."""
    frac = ((np.arange(_ARC_PANELS)[:, None] + _ARC_NODES[None, :]) / _ARC_PANELS).ravel()
    wfrac = np.tile(_ARC_WEIGHTS / _ARC_PANELS, _ARC_PANELS)
    u = y[..., None] * frac  # (F, n, k)
    slope = c[:, 0, None, None] + u * (2.0 * c[:, 1, None, None] + 3.0 * c[:, 2, None, None] * u)
    return y * (np.sqrt(1.0 + slope * slope) @ wfrac)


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
    tol = 1e-15 * max(1.0, float(arc.max(initial=0.0)))
    for _ in range(60):
        f = _poly_arc_length(c, y) - arc
        lo = np.where(f < 0.0, y, lo)
        hi = np.where(f > 0.0, y, hi)
        step = f / np.sqrt(1.0 + _poly_slope(c, y) ** 2)
        y_new = y - step
        outside = (y_new <= lo) | (y_new >= hi)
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
    arc = np.broadcast_to(s * length, (flat.shape[0], s.size))
    y = _poly_y_at_arc(flat, arc)
    x = y * (flat[:, 0, None] + y * (flat[:, 1, None] + flat[:, 2, None] * y))
    pts = np.stack((x, y), axis=-1).reshape((*lead, s.size, 2))
    return rotate(pts, angle) if np.any(angle) else pts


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


# --------------------------------------------------------------------------------------
# fits to measured centerline points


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
        pts3 = rotate(pts3, -angle)  # lab -> root
    return pts3, single, length_m


_MAX_STEP_RAD = 1.0
_ARC_PASSES = 8  # most chord-to-arc corrections in fit_affine (each cuts the error ~100x)


def _arc_positions(
    pts: NDArray[np.float64],
    length: float,
    q: NDArray[np.float64] | None = None,
    s_prev: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Normalised arc positions (t, n) along the polyline from the base, and its length (t,).

    With a fitted ``q`` (t, 2) and the positions ``s_prev`` it was fitted at, each measured
    chord is lengthened by the model's own arc/chord ratio over that stretch (a chord is
    shorter than its arc by about turn^2/24).
    """
    seg = np.diff(pts, axis=1, prepend=np.zeros((pts.shape[0], 1, 2)))
    chord = np.hypot(seg[..., 0], seg[..., 1])
    if q is not None and s_prev is not None:
        (u,) = _affine_residual(pts, s_prev, q, jac=False)
        useg = np.diff(u, axis=1, prepend=np.zeros((pts.shape[0], 1, 2)))
        uchord = np.hypot(useg[..., 0], useg[..., 1])
        ds = np.diff(s_prev, axis=1, prepend=np.zeros((pts.shape[0], 1)))
        ratio = np.where(
            uchord > 1e-12 * np.maximum(ds, 1e-300), ds / np.maximum(uchord, 1e-300), 1.0
        )
        chord = chord * np.maximum(ratio, 1.0)
    cum = np.cumsum(chord, axis=1)
    total = cum[:, -1]
    if np.any(total <= 0.0):
        raise ValueError("points has a frame of zero arc length")
    ratio = total / length
    if np.any((ratio < 0.5) | (ratio > 2.0)):
        worst = float(ratio[np.argmax(np.abs(np.log(ratio)))])
        raise ValueError(
            f"points' arc length is {worst:.3g} x length: points must be in metres, measured "
            "from the base, covering the whole body"
        )
    return cum / total[:, None], total


def _tangent_guess(pts: NDArray[np.float64], s: NDArray[np.float64]) -> NDArray[np.float64]:
    """Linear least-squares q from the polyline's tangent angles: alpha(s) = q1 s + q2 s^2/2."""
    seg = np.diff(pts, axis=1, prepend=np.zeros((pts.shape[0], 1, 2)))
    ang = np.unwrap(np.arctan2(-seg[..., 0], seg[..., 1]), axis=1)  # alpha of each segment
    w = np.hypot(seg[..., 0], seg[..., 1])
    mid = s - 0.5 * np.diff(s, axis=1, prepend=np.zeros((s.shape[0], 1)))
    a = np.stack((mid, 0.5 * mid * mid), axis=-1) * np.sqrt(w)[..., None]
    b = ang * np.sqrt(w)
    ata = np.einsum("tni,tnj->tij", a, a) + 1e-12 * np.eye(2)
    atb = np.einsum("tni,tn->ti", a, b)
    return np.linalg.solve(ata, atb[..., None])[..., 0]


def fit_affine(
    points: ArrayLike,
    length: float,
    q0: ArrayLike | None = None,
    base_angle: ArrayLike | None = None,
    max_iter: int = 50,
) -> NDArray[np.float64]:
    """Least-squares affine curvature ``q`` (rad) for measured centerline points.

    ``points`` is ``(n, 2)`` -> ``q (2,)``, or ``(t, n, 2)`` -> ``(t, 2)``, in metres, in the
    ROOT frame with the base at the origin (pass the servo angle as ``base_angle`` to rotate
    lab-frame points back first). Points may be unevenly spaced and their total arc length
    may differ slightly from ``length``: each point is placed at its own normalised arc
    length along the polyline, and the model's length is a free scale fitted alongside q
    (so a stretched body or a camera scale error does not bend the fit).

    Levenberg-Marquardt over all frames at once (2+1 parameters per frame). ``q0`` ((2,) or
    (t, 2)) is the start; without it each frame starts from the linear fit of its tangent
    angles, and frames that end badly are retried from their neighbour's solution.
    """
    pts, single, length_m = _check_points(points, length, base_angle)
    if max_iter < 1:
        raise ValueError(f"max_iter must be >= 1, got {max_iter}")
    s = _arc_positions(pts, length_m)[0]
    if q0 is None:
        start = _tangent_guess(pts, s)
    else:
        q0_arr = _check_coords("q0", q0, 2)
        try:
            start = np.broadcast_to(q0_arr, (pts.shape[0], 2)).copy()
        except ValueError as exc:
            raise ValueError(f"q0 must be (2,) or ({pts.shape[0]}, 2), got {q0_arr.shape}") from exc
    q, cost = _levenberg_marquardt(pts, s, start, max_iter)
    if q0 is None and pts.shape[0] > 1:
        q, cost = _retry_from_neighbours(pts, s, q, cost, max_iter)
    for _ in range(_ARC_PASSES):
        # Chords are shorter than arcs: re-place the points at the arc lengths the fitted
        # shape implies, and refit from where we are, until the positions settle.
        s_new = _arc_positions(pts, length_m, q, s)[0]
        moved = float(np.max(np.abs(s_new - s)))
        s = s_new
        q, cost = _levenberg_marquardt(pts, s, q, max_iter)
        if moved < 1e-13:
            break
    return q[0] if single else q


def _affine_residual(
    pts: NDArray[np.float64], s: NDArray[np.float64], q: NDArray[np.float64], jac: bool
) -> tuple[NDArray[np.float64], ...]:
    """Unit-length model shape u (t, n, 2) and, with jac, du/dq1, du/dq2 (each (t, n, 2))."""
    zero = np.zeros(q.shape[0])
    ws = _affine_integrals(q[:, 0], q[:, 1], zero, s, jacobian=jac)
    return tuple(np.stack((-w.imag, w.real), axis=-1) for w in ws)


def _solve_scale(pts: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray[np.float64]:
    """Best length scale for a unit-length shape u: a 1-D linear least squares per frame."""
    return np.einsum("tni,tni->t", pts, u) / np.einsum("tni,tni->t", u, u)


def _levenberg_marquardt(
    pts: NDArray[np.float64],
    s: NDArray[np.float64],
    q: NDArray[np.float64],
    max_iter: int,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Batched LM on (q1, q2, scale); returns q (t, 2) and the final cost (t,)."""
    q = q.copy()
    (u,) = _affine_residual(pts, s, q, jac=False)
    scale = _solve_scale(pts, u)
    cost = np.sum((scale[:, None, None] * u - pts) ** 2, axis=(1, 2))
    lam = np.full(q.shape[0], 1e-3)
    active = np.ones(q.shape[0], dtype=bool)
    for _ in range(max_iter):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        p, sp, qa, la = pts[idx], s[idx], q[idx], scale[idx]
        u, du1, du2 = _affine_residual(p, sp, qa, jac=True)
        r = (la[:, None, None] * u - p).reshape(idx.size, -1)
        jmat = np.stack(
            (
                la[:, None] * du1.reshape(idx.size, -1),
                la[:, None] * du2.reshape(idx.size, -1),
                u.reshape(idx.size, -1),
            ),
            axis=-1,
        )
        jtj = np.einsum("tki,tkj->tij", jmat, jmat)
        jtr = np.einsum("tki,tk->ti", jmat, r)
        diag = np.einsum("tii->ti", jtj)
        damped = jtj + (lam[idx, None] * diag)[..., None] * np.eye(3)
        step = np.linalg.solve(damped, -jtr[..., None])[..., 0]
        # Trust region: q moves at most _MAX_STEP_RAD per iteration, so a wild step cannot
        # reach curvatures that need thousands of quadrature panels.
        big = np.max(np.abs(step[:, :2]), axis=1)
        step *= np.minimum(1.0, _MAX_STEP_RAD / np.maximum(big, 1e-300))[:, None]
        q_new = qa + step[:, :2]
        l_new = la + step[:, 2]
        (u_new,) = _affine_residual(p, sp, q_new, jac=False)
        c_new = np.sum((l_new[:, None, None] * u_new - p) ** 2, axis=(1, 2))
        better = c_new < cost[idx]
        acc = idx[better]
        q[acc], scale[acc] = q_new[better], l_new[better]
        lam[acc] = np.maximum(lam[acc] / 3.0, 1e-9)
        lam[idx[~better]] *= 4.0
        # Converged: the step moved q by less than ~1e-10 rad, or the cost stopped falling.
        small = np.max(np.abs(step[:, :2]), axis=1) < 1e-10
        flat = ~better & (np.abs(c_new - cost[idx]) <= 1e-15 * (cost[idx] + 1e-30))
        cost[acc] = c_new[better]
        active[idx[small | flat | (lam[idx] > 1e10)]] = False
    return q, cost


def _retry_from_neighbours(
    pts: NDArray[np.float64],
    s: NDArray[np.float64],
    q: NDArray[np.float64],
    cost: NDArray[np.float64],
    max_iter: int,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Warm start frame to frame where the independent start ended in a poor local minimum.

    A frame whose cost is far above the median is re-solved from the previous and the next
    frame's solution (consecutive camera frames differ little); the better result is kept.
    """
    bad = np.flatnonzero(cost > 25.0 * np.median(cost) + 1e-18)
    q, cost = q.copy(), cost.copy()
    for shift in (1, -1):
        cand = bad[(bad - shift >= 0) & (bad - shift < q.shape[0])]
        if cand.size == 0:
            continue
        q_try, c_try = _levenberg_marquardt(pts[cand], s[cand], q[cand - shift], max_iter)
        better = c_try < cost[cand]
        q[cand[better]], cost[cand[better]] = q_try[better], c_try[better]
    return q, cost


def fit_polynomial(
    points: ArrayLike,
    length: float,
    clamped: bool = False,
    base_angle: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Least-squares cubic ``c = (c1, c2, c3)`` of ``x`` on ``y`` with the base at the origin.

    ``points`` ``(n, 2)`` -> ``(3,)`` or ``(t, n, 2)`` -> ``(t, 3)``, root frame, metres (or
    pass ``base_angle`` to rotate lab-frame points back). ``clamped=True`` fixes ``c1 = 0``
    (the clamped root leaves the body along +y; the LSTM predicts only c2, c3).
    Solved in the scaled variable ``y/length`` for conditioning, by QR per frame.
    """
    pts, single, length_m = _check_points(points, length, base_angle)
    eta = pts[..., 1] / length_m
    powers = (2, 3) if clamped else (1, 2, 3)
    if pts.shape[1] < len(powers):
        raise ValueError(f"points needs at least {len(powers)} points for this fit")
    a = np.stack([eta**k for k in powers], axis=-1)  # (t, n, p)
    b = pts[..., 0] / length_m
    qmat, rmat = np.linalg.qr(a)
    diag = np.abs(np.einsum("tii->ti", rmat))
    if np.any(diag <= 1e-12 * diag.max(initial=1.0)):
        raise ValueError("points do not span y: the cubic x(y) is undetermined (body along x?)")
    coef = np.linalg.solve(rmat, np.einsum("tnp,tn->tp", qmat, b)[..., None])[..., 0]
    # Undo the scaling: x/L = sum a_k (y/L)^k  =>  c_k = a_k / L^(k-1).
    c = np.zeros((pts.shape[0], 3))
    for j, k in enumerate(powers):
        c[:, k - 1] = coef[:, j] / length_m ** (k - 1)
    return c[0] if single else c


# --------------------------------------------------------------------------------------
# the body over time: displacement fields and the tip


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
    arr = _check_coords("q" if model == "affine" else "c", coords, width)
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
