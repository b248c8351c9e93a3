"""Shape models of the tentacle's centerline: the affine-curvature model and the cubic.

Conventions (see docs/shape-and-metrics.md): SI units; the tentacle at rest lies along +y
from its root at the origin; positive curvature bends it toward -x. The *root frame* has
``alpha(0) = 0``; the *lab frame* is the root frame rotated counter-clockwise by the servo's
base angle (adding ``base_angle`` to ``alpha`` is the same rotation).

Affine curvature (the paper's equations (1)-(3)): ``c(s) = q1 + q2*s`` over the normalised
arc length ``s`` in [0, 1], ``alpha(s) = base_angle + q1*s + q2*s**2/2``,
``x(s) = -L int_0^s sin(alpha)``, ``y(s) = +L int_0^s cos(alpha)``. We integrate the complex
exponential ``exp(i*alpha)`` with the Euler-Maclaurin corrected trapezoid rule (the end
derivatives of ``exp(i*alpha)`` are known in closed form because alpha is quadratic) on
steps short enough that the first dropped term is ~1e-14: exact to rounding for every
``q`` (the Fresnel closed form loses digits as ``q2 -> 0``; this does not care), and fast
(a compiled numba kernel, a rotation recurrence instead of most cos/sin calls).

Cubic (the paper's polynomial fit): ``x(y) = c1*y + c2*y**2 + c3*y**3`` in the root frame,
``c1`` dimensionless, ``c2`` in 1/m, ``c3`` in 1/m**2; points are placed at arc length
``s*L`` along the curve (the tip is at arc length ``L``, not at ``y = L``).

Importing this module loads only numpy (never torch); numba is imported, and the kernel
compiled or loaded from numba's on-disk cache, on the first affine computation.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.polynomial.legendre import leggauss
from numpy.typing import ArrayLike, NDArray

Model = Literal["affine", "polynomial"]
Frame = Literal["root", "lab"]

# Gauss-Legendre rule on [0, 1] for the cubic's arc length integral.
_x8, _w8 = leggauss(8)
_ARC_NODES, _ARC_WEIGHTS = (_x8 + 1.0) / 2.0, _w8 / 2.0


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


# --------------------------------------------------------------------------------------
# the affine-curvature model: a compiled integrator of exp(i alpha)

# Euler-Maclaurin weights B_2p / (2p)! for p = 1..4.
_EM_C1 = 1.0 / 12.0
_EM_C2 = -1.0 / 720.0
_EM_C3 = 1.0 / 30240.0
_EM_C4 = -1.0 / 1209600.0
# Largest step (in units of s) times the local rate |alpha'| + sqrt|alpha''|: the first
# dropped Euler-Maclaurin term is then ~ 2 (0.25 / 2 pi)^10 ~ 2e-14 of the step.
_EM_STEP_TURN = 0.25
_RESEED = 32  # recompute exp(i alpha) directly every this many recurrence steps

_KERNEL = None


def _build_kernel():
    """Compile (once per process; cached on disk by numba) the centerline integrator.

    For each frame it walks the s positions in order. Each interval is cut into m equal
    steps short enough for the corrected trapezoid rule (Euler-Maclaurin with the end
    derivatives of exp(i alpha), which are known in closed form because alpha is
    quadratic: f^(n) = H_n(i alpha', i alpha'') f, Hermite-like polynomials). exp(i alpha)
    on the steps comes from a rotation recurrence (two complex products a step) reseeded
    with cos/sin every _RESEED steps, so a frame costs few transcendental calls.
    """
    import numba  # deferred: importing estimators.shape stays light

    c1, c2, c3, c4 = _EM_C1, _EM_C2, _EM_C3, _EM_C4
    step_turn, reseed = _EM_STEP_TURN, _RESEED

    @numba.njit(cache=True, nogil=True)
    def kernel(q1, q2, a0, s, order, scale, jac, out0, out1, out2):
        # Helpers live inside the kernel (numba inlines inner functions): a kernel that
        # called other dispatchers would miss numba's on-disk cache and recompile each run.
        def correction(hp: float, kappa: float, dkappa: float, f: complex) -> complex:
            # hp sum_p c_p hp^(2p-1) H_(2p-1)(i kappa, i dkappa) f; u = hp kappa, v = hp^2 dkappa
            u = hp * kappa
            v = hp * hp * dkappa
            uu = u * u
            re = u * v * (-3.0 * c2 + uu * (10.0 * c3 - 21.0 * c4 * uu) + 105.0 * c4 * v * v)
            im = u * (
                c1
                - c2 * uu
                + c3 * uu * uu
                - 15.0 * c3 * v * v
                - c4 * uu * uu * uu
                + 105.0 * c4 * uu * v * v
            )
            return hp * complex(re, im) * f

        def cis(x: float) -> complex:
            return complex(np.cos(x), np.sin(x))

        n_frames = q1.shape[0]
        n = s.shape[1]
        shared = s.shape[0] == 1
        for fr in range(n_frames):
            row = 0 if shared else fr
            k1 = q1[fr]
            k2 = q2[fr]
            base = a0[fr]
            root_q2 = np.sqrt(abs(k2))
            acc = 0j
            acc1 = 0j
            acc2 = 0j
            prev = 0.0
            f_prev = cis(base)  # exp(i alpha) at the interval's start
            hp_prev = 0.0
            corr_prev = 0j  # correction at prev computed with hp_prev
            d = 0j
            e = 0j
            since = 0
            have_rec = False
            for k in range(n):
                sk = s[row, k]
                h = sk - prev
                at = order[k]
                if h == 0.0:
                    out0[fr, at, 0] = -scale * acc.imag
                    out0[fr, at, 1] = scale * acc.real
                    if jac:
                        out1[fr, at, 0] = -scale * acc1.imag
                        out1[fr, at, 1] = scale * acc1.real
                        out2[fr, at, 0] = -scale * acc2.imag
                        out2[fr, at, 1] = scale * acc2.real
                    continue
                rate = max(abs(k1 + k2 * prev), abs(k1 + k2 * sk)) + root_q2
                # h < 0 (a point before the previous one) integrates backwards: the rule
                # is analytic in the step, so the sign needs no special case.
                m = max(1, int(np.ceil(abs(h) * rate / step_turn)))
                hp = h / m
                kap0 = k1 + k2 * prev
                same_step = abs(hp - hp_prev) <= 1e-12 * abs(hp)
                corr_start = corr_prev if same_step else correction(hp, kap0, k2, f_prev)
                # A lone step of a new length: evaluate exp(i alpha) at its end directly.
                # Runs of equal steps (uniform s): the recurrence, seeded once.
                direct = (not same_step) and m == 1
                if not direct and not (same_step and have_rec):
                    d = cis(hp * (kap0 + 0.5 * k2 * hp))
                    e = cis(k2 * hp * hp)
                    have_rec = True
                if direct:
                    have_rec = False
                f = f_prev
                tsum = 0.5 * f
                g1 = 0.5 * prev * f
                g2 = 0.5 * prev * prev * f
                d1_start = 1j * f - prev * kap0 * f
                d2_start = 1j * prev * f - 0.5 * prev * prev * kap0 * f
                for j in range(1, m + 1):
                    since += 1
                    v = prev + j * hp
                    if direct:
                        f = cis(base + v * (k1 + 0.5 * k2 * v))
                    elif since >= reseed:
                        # reseed: direct values at this node bound the recurrence's drift
                        alpha = base + v * (k1 + 0.5 * k2 * v)
                        f = cis(alpha)
                        d = cis(hp * (k1 + k2 * v + 0.5 * k2 * hp))
                        since = 0
                    else:
                        f = f * d
                        d = d * e
                    if j == m:
                        tsum += 0.5 * f
                        if jac:
                            g1 += 0.5 * v * f
                            g2 += 0.5 * v * v * f
                    else:
                        tsum += f
                        if jac:
                            g1 += v * f
                            g2 += v * v * f
                kap_end = k1 + k2 * sk
                corr_end = correction(hp, kap_end, k2, f)
                acc += hp * tsum - corr_end + corr_start
                out0[fr, at, 0] = -scale * acc.imag
                out0[fr, at, 1] = scale * acc.real
                if jac:
                    # int i v f and int i v^2/2 f: trapezoid with the first end correction.
                    d1_end = 1j * f - sk * kap_end * f
                    d2_end = 1j * sk * f - 0.5 * sk * sk * kap_end * f
                    acc1 += 1j * hp * g1 - hp * hp / 12.0 * (d1_end - d1_start)
                    acc2 += 0.5j * hp * g2 - hp * hp / 12.0 * (d2_end - d2_start)
                    out1[fr, at, 0] = -scale * acc1.imag
                    out1[fr, at, 1] = scale * acc1.real
                    out2[fr, at, 0] = -scale * acc2.imag
                    out2[fr, at, 1] = scale * acc2.real
                prev = sk
                f_prev = f
                hp_prev = hp
                corr_prev = corr_end
        return 0

    return kernel


def _affine_points(
    q1: NDArray[np.float64],
    q2: NDArray[np.float64],
    a0: NDArray[np.float64],
    s: NDArray[np.float64],
    scale: float = 1.0,
    jacobian: bool = False,
) -> tuple[NDArray[np.float64], ...]:
    """Centerline points ``(F, n, 2)`` = scale * (-Im W, Re W), ``W = int_0^s exp(i alpha)``.

    ``q1, q2, a0`` are ``(F,)``; ``s`` is ``(n,)`` or ``(F, n)``, in any order (ascending
    is fastest: the kernel integrates from each position to the next, backwards if need
    be). With ``jacobian`` also the q1 and q2 derivatives of the points (from
    ``int i v e^{i alpha}`` and ``int i v^2/2 e^{i alpha}``, to ~1e-5: they only steer fits).
    """
    global _KERNEL
    if _KERNEL is None:
        _KERNEL = _build_kernel()
    n_frames = q1.shape[0]
    if s.ndim == 1:
        order = np.argsort(s, kind="stable")
        s2 = np.ascontiguousarray(s[order][None, :], dtype=np.float64)
    else:
        order = np.arange(s.shape[-1])
        s2 = np.ascontiguousarray(s, dtype=np.float64)
    n = s2.shape[1]
    out0 = np.empty((n_frames, n, 2))
    shape_j = out0.shape if jacobian else (1, 1, 2)
    out1 = np.empty(shape_j)
    out2 = np.empty(shape_j)
    _KERNEL(
        np.ascontiguousarray(q1, dtype=np.float64),
        np.ascontiguousarray(q2, dtype=np.float64),
        np.ascontiguousarray(a0, dtype=np.float64),
        s2,
        order,
        float(scale),
        jacobian,
        out0,
        out1,
        out2,
    )
    return (out0, out1, out2) if jacobian else (out0,)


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


# --------------------------------------------------------------------------------------
# the cubic model x(y) = c1 y + c2 y^2 + c3 y^3 (root frame)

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
        pts3 = _rotate(pts3, -angle)  # lab -> root
    return pts3, single, length_m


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
        jtj = np.empty((idx.size, 3, 3))
        jtr = np.empty((idx.size, 3))
        for k in range(3):
            jt_fixed = j_t[k] * fixed
            jtr[:, k] = np.einsum("tn,tn->t", j_n[k], r_n) + np.einsum("tn,tn->t", jt_fixed, r_t)
            for m in range(k, 3):
                v = np.einsum("tn,tn->t", j_n[k], j_n[m]) + np.einsum("tn,tn->t", jt_fixed, j_t[m])
                jtj[:, k, m] = jtj[:, m, k] = v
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
