"""The compiled integrator of the affine-curvature model: ``int_0^s exp(i alpha)``.

``alpha(s) = a0 + q1*s + q2*s**2/2`` is quadratic, so the end derivatives of
``exp(i alpha)`` are known in closed form and the Euler-Maclaurin corrected trapezoid rule
is exact to rounding on short enough steps (see the package docstring). The numba kernel
is compiled on the first call, or loaded from numba's on-disk cache (``__pycache__`` beside
this file); numba is imported only then, so importing the package stays light.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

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
