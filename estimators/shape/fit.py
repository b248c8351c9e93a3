"""Fits of the two shape models to measured centerline points (metres, root frame).

``fit_affine``: batched orthogonal-distance Levenberg-Marquardt for ``q`` (with a free
length scale and free arc positions, warm-started retries of frames that end badly).
``fit_polynomial``: linear least squares for the cubic's ``c``, by QR per frame.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from estimators.shape.inputs import _check_points, _check_q
from estimators.shape.kernel import _affine_points

_MAX_STEP_RAD = 1.0


def _arc_positions(pts: NDArray[np.float64], length: float) -> NDArray[np.float64]:
    """Normalised arc positions (t, n) of the points along their polyline from the base.

    Checks the input too: a zero-length frame, or one whose length is far from ``length``
    (points in millimetres, or not covering the body), is an error.
    """
    seg = np.diff(pts, axis=1, prepend=np.zeros((pts.shape[0], 1, 2)))
    cum = np.cumsum(np.hypot(seg[..., 0], seg[..., 1]), axis=1)
    total = cum[:, -1]
    if np.any(total <= 0.0):
        raise ValueError("points has a frame of zero arc length")
    ratio = total / length
    if np.any((ratio < 0.5) | (ratio > 2.0)):
        worst = float(ratio[np.argmax(np.abs(np.log(ratio)))])
        raise ValueError(
            f"points' arc length is {worst:.3g} x length: points must be in metres, "
            "measured from the base, covering the whole body"
        )
    return cum / total[:, None]


_GUESS_CHORDS = 10  # chords of the initial guess: long enough that noise barely tilts them


def _tangent_guess(pts: NDArray[np.float64], s: NDArray[np.float64]) -> NDArray[np.float64]:
    """Linear least-squares q from chord angles: alpha(s) = q1 s + q2 s^2/2.

    The polyline is resampled at a few equally spaced arc positions; a chord's direction is
    the tangent's at its middle (exactly so on a circle), and chords many points long are
    not thrown about by noise on closely spaced points, so unwrapping them is safe.
    """
    n_frames, n = s.shape
    k = min(_GUESS_CHORDS, n)
    grid = np.linspace(0.0, 1.0, k + 1)
    full_s = np.concatenate((np.zeros((n_frames, 1)), s), axis=1)
    full_p = np.concatenate((np.zeros((n_frames, 1, 2)), pts), axis=1)
    # Linear interpolation of each frame's polyline at the grid positions (vectorised).
    hi = np.clip(np.sum(full_s[:, :, None] < grid[None, None, :], axis=1), 1, n)  # (t, k+1)
    lo = hi - 1
    s_lo = np.take_along_axis(full_s, lo, axis=1)
    s_hi = np.take_along_axis(full_s, hi, axis=1)
    frac = np.clip((grid[None, :] - s_lo) / np.maximum(s_hi - s_lo, 1e-300), 0.0, 1.0)
    p_lo = np.take_along_axis(full_p, lo[..., None], axis=1)
    p_hi = np.take_along_axis(full_p, hi[..., None], axis=1)
    samples = p_lo + frac[..., None] * (p_hi - p_lo)  # (t, k+1, 2)
    seg = np.diff(samples, axis=1)
    ang = np.unwrap(np.arctan2(-seg[..., 0], seg[..., 1]), axis=1)  # (t, k)
    mid = 0.5 * (grid[1:] + grid[:-1])
    design = np.stack((mid, 0.5 * mid * mid), axis=-1)  # (k, 2), the same for every frame
    coef, *_ = np.linalg.lstsq(design, ang.T, rcond=None)
    return np.asarray(coef.T, dtype=np.float64)  # float64 already; numpy's stubs lose it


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
    lab-frame points back first), running from the base to the tip (the last point IS the
    tip). Points may be unevenly spaced and their total arc length may differ slightly from
    ``length``: the model's length is a free scale fitted alongside q (a stretched body or
    a camera scale error does not bend the fit), and each point's arc position is free too
    (orthogonal distance regression, starting from its normalised chord length).

    Levenberg-Marquardt over all frames at once. ``q0`` ((2,) or (t, 2)) is the start;
    without it each frame starts from the linear fit of its chord angles, and frames that
    end far worse than the rest are retried warm-started from their neighbour's solution.
    ``length`` also checks the input: points whose length is not within a factor 2 of it
    are an error (millimetres, a partial body).
    """
    pts, single, length_m = _check_points(points, length, base_angle)
    if max_iter < 1:
        raise ValueError(f"max_iter must be >= 1, got {max_iter}")
    s = _arc_positions(pts, length_m)
    if q0 is None:
        start = _tangent_guess(pts, s)
    else:
        q0_arr = _check_q(q0, "q0")
        try:
            start = np.broadcast_to(q0_arr, (pts.shape[0], 2)).copy()
        except ValueError as exc:
            raise ValueError(f"q0 must be (2,) or ({pts.shape[0]}, 2), got {q0_arr.shape}") from exc
    q, cost, s = _levenberg_marquardt(pts, s, start, max_iter, tol=1e-11)
    if q0 is None and pts.shape[0] > 1:
        q = _retry_from_neighbours(pts, s, q, cost, max_iter)
    return q[0] if single else q


def _affine_residual(
    pts: NDArray[np.float64], s: NDArray[np.float64], q: NDArray[np.float64], jac: bool
) -> tuple[NDArray[np.float64], ...]:
    """Unit-length model shape u (t, n, 2) and, with jac, du/dq1, du/dq2 (each (t, n, 2))."""
    zero = np.zeros(q.shape[0])
    return _affine_points(q[:, 0], q[:, 1], zero, s, 1.0, jacobian=jac)


def _reduced_normal_equations(
    u: NDArray[np.float64],
    du1: NDArray[np.float64],
    du2: NDArray[np.float64],
    r: NDArray[np.float64],
    qa: NDArray[np.float64],
    sa: NDArray[np.float64],
    la: NDArray[np.float64],
) -> tuple[
    NDArray[np.float64],
    NDArray[np.float64],
    list[NDArray[np.float64]],
    NDArray[np.float64],
    NDArray[np.float64],
]:
    """The 3x3 normal equations of (q1, q2, scale) with the free s_i eliminated.

    Args:
        u, du1, du2: the unit-length shape and its q-derivatives at the points, (t, n, 2).
        r: the residuals scale * u - p, (t, n, 2).
        qa: (t, 2) curvature coordinates; sa: (t, n) arc positions; la: (t,) scales.

    Returns:
        jtj (t, 3, 3), jtr (t, 3), the tangential Jacobian parts j_t (3 arrays (t, n)), the
        tangential residuals r_t (t, n), and ``fixed`` (t, n): 1 where a point's arc position
        is held (the tip, a base point pushed below s = 0).
    """
    alpha = sa * (qa[:, :1] + 0.5 * qa[:, 1:] * sa)
    cos_a, sin_a = np.cos(alpha), np.sin(alpha)
    # Unit tangent (-sin, cos) and normal (cos, sin) at each point; J's columns are
    # scale*du1, scale*du2, u. Free points enter by their normal parts only; the tip
    # by both.
    cols = (la[:, None, None] * du1, la[:, None, None] * du2, u)
    j_n = [c[..., 0] * cos_a + c[..., 1] * sin_a for c in cols]  # (t, n) each
    j_t = [c[..., 1] * cos_a - c[..., 0] * sin_a for c in cols]
    r_n = r[..., 0] * cos_a + r[..., 1] * sin_a
    r_t = r[..., 1] * cos_a - r[..., 0] * sin_a
    # Fixed points: the tip, and any point held at the base (s = 0) that would move
    # below it (noise on a base point); their tangential parts count too.
    fixed = np.zeros(sa.shape)
    fixed[:, -1] = 1.0
    fixed[(sa <= 0.0) & (r_t > 0.0)] = 1.0
    jtj = np.empty((qa.shape[0], 3, 3))
    jtr = np.empty((qa.shape[0], 3))
    for k in range(3):
        jt_fixed = j_t[k] * fixed
        jtr[:, k] = np.einsum("tn,tn->t", j_n[k], r_n) + np.einsum("tn,tn->t", jt_fixed, r_t)
        for m in range(k, 3):
            v = np.einsum("tn,tn->t", j_n[k], j_n[m]) + np.einsum("tn,tn->t", jt_fixed, j_t[m])
            jtj[:, k, m] = jtj[:, m, k] = v
    return jtj, jtr, j_t, r_t, fixed


def _levenberg_marquardt(
    pts: NDArray[np.float64],
    s: NDArray[np.float64],
    q: NDArray[np.float64],
    max_iter: int,
    tol: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Batched orthogonal-distance Levenberg-Marquardt on (q1, q2, scale, s_1..s_n-1).

    The residual is ``scale * u(q; s_i) - p_i`` with u the unit-length shape, and every
    point's arc position s_i is free (chord positions are only the start: chords are
    shorter than arcs), except the last point's, which is the tip at s = 1 and pins the
    body's length. The s_i are eliminated exactly (a Schur complement): a point's
    tangential residual is absorbed by moving it along the curve, so only its normal
    component enters the 3x3 normal equations of (q1, q2, scale), and each s_i then takes
    its linearised step. Each iteration costs two kernel calls and a few reductions.
    A frame stops when q moves less than ``tol`` rad and its points less than 1e-12, when
    its cost changes only at rounding level, or when damping stops helping.
    Returns q (t, 2), the final cost (t,), and s (t, n).
    """
    q, s = q.copy(), s.copy()
    t_all = s.shape[0]
    (u,) = _affine_residual(pts, s, q, jac=False)
    scale = np.einsum("tni,tni->t", pts, u) / np.einsum("tni,tni->t", u, u)
    cost = np.zeros(t_all)
    lam = np.full(t_all, 1e-3)
    active = np.ones(t_all, dtype=bool)
    eye = np.eye(3)
    for _ in range(max_iter):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        p, qa, la, sa = pts[idx], q[idx], scale[idx], s[idx]
        u, du1, du2 = _affine_residual(p, sa, qa, True)
        r = la[:, None, None] * u - p  # formed directly: no cancellation near the optimum
        c_old = np.einsum("tni,tni->t", r, r)
        cost[idx] = c_old
        jtj, jtr, j_t, r_t, fixed = _reduced_normal_equations(u, du1, du2, r, qa, sa, la)
        diag = np.einsum("tii->ti", jtj)
        damped = jtj + (lam[idx, None] * diag)[..., None] * eye
        step = np.linalg.solve(damped, -jtr[..., None])[..., 0]
        # Trust region: q moves at most _MAX_STEP_RAD per iteration, so a wild step cannot
        # reach curvatures that need thousands of integration steps.
        big = np.max(np.abs(step[:, :2]), axis=1)
        step *= np.minimum(1.0, _MAX_STEP_RAD / np.maximum(big, 1e-300))[:, None]
        q_new = qa + step[:, :2]
        l_new = la + step[:, 2]
        ds = -(r_t + sum(j_t[k] * step[:, k, None] for k in range(3))) / la[:, None]
        ds *= 1.0 - fixed
        s_new = np.clip(sa + ds, 0.0, 1.0)
        (u_new,) = _affine_residual(p, s_new, q_new, jac=False)
        r_new = l_new[:, None, None] * u_new - p
        c_new = np.einsum("tni,tni->t", r_new, r_new)
        better = c_new < c_old
        acc = idx[better]
        q[acc], scale[acc], cost[acc], s[acc] = (
            q_new[better],
            l_new[better],
            c_new[better],
            s_new[better],
        )
        lam[acc] = np.maximum(lam[acc] / 5.0, 1e-12)
        lam[idx[~better]] *= 4.0
        # Points moved (after the clip: a noisy base point may want s < 0 and stays at 0).
        settled = np.max(np.abs(s_new - sa), axis=1) < 1e-12
        # Rounding-level cost change: noisy data fixes q only to its noise, and chasing tol
        # below that would just inflate the damping.
        flat = np.abs(c_new - c_old) <= 1e-13 * c_old
        done = ((big < tol) & settled) | flat | (lam[idx] > 1e8)
        active[idx[done]] = False
    return q, np.maximum(cost, 0.0), s


def _retry_from_neighbours(
    pts: NDArray[np.float64],
    s: NDArray[np.float64],
    q: NDArray[np.float64],
    cost: NDArray[np.float64],
    max_iter: int,
) -> NDArray[np.float64]:
    """Warm start frame to frame where the independent start ended in a poor local minimum.

    A frame whose residual is far above the median (and above 1e-4 of the body's size) is
    re-solved from the previous and from the next frame's solution (consecutive camera
    frames differ little); the better result is kept.
    """
    rms = np.sqrt(cost / (pts.shape[1] * 2))
    size = np.sqrt(np.mean(np.sum(pts**2, axis=2), axis=1))
    bad = np.flatnonzero((rms > 5.0 * np.median(rms)) & (rms > 1e-4 * size))
    q, cost = q.copy(), cost.copy()
    for shift in (1, -1):
        cand = bad[(bad - shift >= 0) & (bad - shift < q.shape[0])]
        if cand.size == 0:
            continue
        q_try, c_try, _ = _levenberg_marquardt(pts[cand], s[cand], q[cand - shift], max_iter, 1e-11)
        better = c_try < cost[cand]
        q[cand[better]], cost[cand[better]] = q_try[better], c_try[better]
    return q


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
