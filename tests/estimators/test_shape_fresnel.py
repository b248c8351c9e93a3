"""The affine model and its fit against the Fresnel integrals: a closed form of equation (3).

With ``alpha(s) = q1*s + q2*s**2/2`` and ``q2 > 0``, completing the square gives
``alpha = (pi/2) u**2 - q1**2 / (2 q2)`` with ``u = a (s + q1/q2)``, ``a = sqrt(q2/pi)``, so
``int_0^s exp(i alpha) dv = exp(-i q1**2/(2 q2)) (E(u(s)) - E(u(0))) / a`` where
``E = C + i S`` are the Fresnel integrals (scipy.special.fresnel, independent of our kernel).
``q2 < 0`` is the mirror image: ``W(q) = conj(W(-q))``. The centerline is
``x = -L Im W``, ``y = L Re W`` (docs/shape-and-metrics.md).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import fresnel

from estimators.shape import affine_centerline, affine_tip, fit_affine

L = 0.22
# q2 away from 0 and |q1/q2| moderate: there the closed form keeps its digits.
CASES = [(0.0, 4.0), (1.5, -3.0), (-2.0, 6.0), (3.0, 5.0), (-1.0, -7.5)]


def fresnel_points(q1: float, q2: float, s: np.ndarray, length: float) -> np.ndarray:
    """Centerline points (n, 2) of the affine model from the Fresnel integrals."""
    if q2 < 0.0:
        mirrored = fresnel_points(-q1, -q2, s, length)
        return mirrored * np.array([-1.0, 1.0])  # conj(W): x = -L Im W flips sign
    a = np.sqrt(q2 / np.pi)
    sin_u, cos_u = fresnel(a * (s + q1 / q2))
    sin_0, cos_0 = fresnel(a * q1 / q2)
    w = np.exp(-0.5j * q1 * q1 / q2) * ((cos_u - cos_0) + 1j * (sin_u - sin_0)) / a
    return np.stack((-length * w.imag, length * w.real), axis=-1)


@pytest.mark.parametrize(("q1", "q2"), CASES)
def test_affine_centerline_is_the_fresnel_closed_form(q1: float, q2: float) -> None:
    s = np.linspace(0.0, 1.0, 41)
    np.testing.assert_allclose(
        affine_centerline([q1, q2], s, L), fresnel_points(q1, q2, s, L), rtol=0, atol=1e-13 * L
    )
    np.testing.assert_allclose(
        affine_tip([q1, q2], L), fresnel_points(q1, q2, np.ones(1), L)[0], rtol=0, atol=1e-13 * L
    )


def test_fit_affine_recovers_q_from_fresnel_points_uneven_and_stretched() -> None:
    # Uneven arc positions on a body 3 % longer than nominal: the fit's free scale and free
    # arc positions must still land on the q that drew the points.
    rng = np.random.default_rng(26)
    s = np.r_[0.0, np.sort(rng.uniform(0.0, 1.0, 30)), 1.0]
    pts = np.array([fresnel_points(q1, q2, s, 1.03 * L) for q1, q2 in CASES])
    np.testing.assert_allclose(fit_affine(pts, L), np.array(CASES), rtol=0, atol=1e-8)


def test_fit_affine_recovers_q_from_fresnel_points_in_the_lab_frame() -> None:
    # The same shapes pitched by the servo: lab points are the root ones rotated
    # counter-clockwise by the base angle.
    base = np.array([0.3, -0.5, 0.1, 0.0, 1.2])
    s = np.linspace(0.0, 1.0, 25)
    lab = []
    for (q1, q2), b in zip(CASES, base, strict=True):
        x, y = fresnel_points(q1, q2, s, L).T
        lab.append(np.stack((np.cos(b) * x - np.sin(b) * y, np.sin(b) * x + np.cos(b) * y), -1))
    np.testing.assert_allclose(
        fit_affine(np.array(lab), L, base_angle=base), np.array(CASES), rtol=0, atol=1e-8
    )
