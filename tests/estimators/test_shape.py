"""estimators.shape against independent truths: circles, lines, adaptive quadrature, arc lengths."""

from __future__ import annotations

import math
import subprocess
import sys
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad

from estimators.shape import (
    affine_centerline,
    affine_tip,
    fit_affine,
    fit_polynomial,
    lateral_displacement,
    polynomial_centerline,
    polynomial_tip,
    tip_positions,
    tip_range,
)

L = 0.22


def quad_point(q1: float, q2: float, s: float, length: float, base: float = 0.0) -> np.ndarray:
    """The paper's equation (3) by adaptive quadrature (scipy's QUADPACK), independent of us."""

    def alpha(v: float) -> float:
        return base + q1 * v + 0.5 * q2 * v * v

    opts = {"epsabs": 1e-14, "epsrel": 1e-13, "limit": 400}
    x = -length * quad(lambda v: math.sin(alpha(v)), 0.0, s, **opts)[0]
    y = length * quad(lambda v: math.cos(alpha(v)), 0.0, s, **opts)[0]
    return np.array([x, y])


# --------------------------------------------------------------------------------------
# affine model


def test_zero_curvature_is_a_straight_line_along_plus_y() -> None:
    s = np.linspace(0.0, 1.0, 7)
    pts = affine_centerline([0.0, 0.0], s, L)
    np.testing.assert_allclose(pts[:, 0], 0.0, atol=1e-16)
    np.testing.assert_allclose(pts[:, 1], s * L, rtol=1e-15, atol=1e-17)


@pytest.mark.parametrize("q1", [0.3, 2.0, -1.5, 6.0, -10.0])
def test_constant_curvature_is_a_circular_arc(q1: float) -> None:
    # Curvature q1/L (1/m): a circle of radius R = L/q1 through the origin, tangent to +y,
    # its centre at (-R, 0) (positive curvature bends toward -x).
    s = np.linspace(0.0, 1.0, 33)
    pts = affine_centerline([q1, 0.0], s, L)
    radius = L / q1
    theta = q1 * s
    expected = np.stack((-radius * (1.0 - np.cos(theta)), radius * np.sin(theta)), axis=-1)
    np.testing.assert_allclose(pts, expected, rtol=0, atol=1e-15 * L * max(1.0, abs(q1)))
    # Every point lies on that circle.
    np.testing.assert_allclose(np.hypot(pts[:, 0] + radius, pts[:, 1]), abs(radius), rtol=1e-13)


@pytest.mark.parametrize(
    "q",
    [(1.0, 1e-9), (1.0, -1e-9), (-2.0, 1e-12), (3.0, -2.0), (-10.0, 10.0), (10.0, -10.0),
     (0.0, 10.0), (0.0, -10.0), (-7.0, 25.0), (0.5, -30.0)],
)  # fmt: skip
def test_affine_agrees_with_adaptive_quadrature(q: tuple[float, float]) -> None:
    s = np.array([0.0, 0.013, 0.1, 0.37, 0.5, 0.81, 1.0])
    base = 0.4
    pts = affine_centerline(np.array(q), s, L, base)
    expected = np.array([quad_point(q[0], q[1], si, L, base) for si in s])
    np.testing.assert_allclose(pts, expected, rtol=0, atol=2e-13 * L)


@settings(max_examples=40, deadline=None)
@given(
    q1=st.floats(-12.0, 12.0),
    q2=st.one_of(st.floats(-20.0, 20.0), st.floats(-1e-8, 1e-8)),
    s=st.floats(0.0, 1.0),
)
def test_affine_agrees_with_quadrature_property(q1: float, q2: float, s: float) -> None:
    got = affine_centerline([q1, q2], [s], L)[0]
    # 1e-12 L is 0.2 pm: a few hundred ulps of rounding in the closed form (at q = (0, 0.5),
    # s = 0.5 it is 6.4e-14 m, confirmed against mpmath at 40 digits), far below any physics.
    np.testing.assert_allclose(got, quad_point(q1, q2, s, L), rtol=0, atol=1e-12 * L)


def test_kernel_integrates_per_frame_positions_in_any_order() -> None:
    # The fits hand the kernel one row of positions per frame, not always ascending
    # (points of a noisy centerline may swap): it must integrate backwards correctly.
    from estimators.shape import _affine_points

    q = np.array([[2.0, -3.0], [-1.0, 6.0]])
    s = np.array([[0.3, 0.9, 0.1, 1.0, 0.5], [1.0, 0.0, 0.7, 0.2, 0.2]])
    pts, d1, d2 = _affine_points(q[:, 0], q[:, 1], np.zeros(2), s, L, jacobian=True)
    for f in range(2):
        for k in range(5):
            np.testing.assert_allclose(pts[f, k], quad_point(*q[f], s[f, k], L), atol=2e-13 * L)
    # Jacobian columns against central differences of the exact points.
    eps = 1e-6
    for col, dq in ((d1, [eps, 0.0]), (d2, [0.0, eps])):
        hi = _affine_points(q[:, 0] + dq[0], q[:, 1] + dq[1], np.zeros(2), s, L)[0]
        lo = _affine_points(q[:, 0] - dq[0], q[:, 1] - dq[1], np.zeros(2), s, L)[0]
        np.testing.assert_allclose(col, (hi - lo) / (2 * eps), atol=1e-5 * L)  # steers only


def test_broadcasting_over_leading_dims_and_base_angle() -> None:
    rng = np.random.default_rng(1)
    q = rng.uniform(-3, 3, (4, 3, 2))
    base = rng.uniform(-0.5, 0.5, (4, 3))
    s = np.array([1.0, 0.25, 0.5])  # any order
    pts = affine_centerline(q, s, L, base)
    assert pts.shape == (4, 3, 3, 2)
    for i, j, k in [(0, 0, 0), (3, 2, 1), (2, 1, 2)]:
        np.testing.assert_allclose(
            pts[i, j, k], quad_point(*q[i, j], s[k], L, base[i, j]), atol=2e-13 * L
        )


def test_base_angle_of_straight_body_points_it_by_that_angle() -> None:
    # A straight body rotated counter-clockwise by theta from +y: tip at L(-sin, cos).
    theta = np.array([0.3, -0.7])
    tip = affine_tip(np.zeros((2, 2)), L, theta)
    np.testing.assert_allclose(tip, L * np.stack((-np.sin(theta), np.cos(theta)), -1), atol=1e-16)


def test_affine_tip_is_the_end_of_the_centerline() -> None:
    q = np.array([[1.2, -0.4], [-3.0, 5.0]])
    np.testing.assert_allclose(affine_tip(q, L)[1], quad_point(-3.0, 5.0, 1.0, L), atol=1e-14)


# --------------------------------------------------------------------------------------
# polynomial model


def parabola_arc(c2: float, y: float) -> float:
    """Closed-form arc length of x = c2 y^2 from 0 to y."""
    u = 2.0 * c2 * y
    return (u * math.sqrt(1.0 + u * u) + math.asinh(u)) / (4.0 * c2)


def test_straight_polynomial_tip_is_at_arc_length_l() -> None:
    c1 = 0.4
    tip = polynomial_tip([c1, 0.0, 0.0], L)
    np.testing.assert_allclose(tip, L * np.array([c1, 1.0]) / math.hypot(1.0, c1), atol=1e-16)


@pytest.mark.parametrize("c2", [0.5, 3.0, -6.0, 12.0])
def test_parabola_points_sit_at_their_arc_length(c2: float) -> None:
    s = np.array([0.2, 0.5, 1.0])
    pts = polynomial_centerline([0.0, c2, 0.0], s, L)
    np.testing.assert_allclose(pts[:, 0], c2 * pts[:, 1] ** 2, rtol=1e-14)
    arcs = [parabola_arc(c2, y) for y in pts[:, 1]]
    np.testing.assert_allclose(arcs, s * L, rtol=1e-13)
    assert pts[-1, 1] < L  # the tip is not at y = L


def test_cubic_tip_arc_length_by_quadrature() -> None:
    c = np.array([0.1, -2.0, 15.0])
    tip = polynomial_tip(c, L, base_angle=0.0)
    slope = lambda y: c[0] + 2 * c[1] * y + 3 * c[2] * y * y  # noqa: E731
    arc = quad(lambda y: math.sqrt(1 + slope(y) ** 2), 0.0, tip[1], epsabs=1e-15)[0]
    assert arc == pytest.approx(L, rel=1e-13)
    assert tip[0] == pytest.approx(c[0] * tip[1] + c[1] * tip[1] ** 2 + c[2] * tip[1] ** 3)


def test_cubic_points_in_any_order_sit_at_their_arc_length() -> None:
    c = np.array([0.0, 8.0, -30.0])  # strongly bent: the slope reaches about 3
    s = np.array([0.9, 0.1, 0.5, 0.0, 0.73])
    pts = polynomial_centerline(c, s, L)
    slope = lambda y: c[0] + 2 * c[1] * y + 3 * c[2] * y * y  # noqa: E731
    for (x, y), si in zip(pts, s, strict=True):
        arc = quad(lambda u: math.sqrt(1 + slope(u) ** 2), 0.0, y, epsabs=1e-15)[0]
        assert arc == pytest.approx(si * L, rel=1e-12, abs=1e-15)
        assert x == pytest.approx(c[1] * y**2 + c[2] * y**3, rel=1e-13, abs=1e-16)


def test_polynomial_lab_frame_rotates_the_root_shape() -> None:
    c = np.array([[0.0, 2.0, -4.0]])
    theta = 0.5
    root = polynomial_centerline(c, [1.0], L)[0, 0]
    lab = polynomial_centerline(c, [1.0], L, base_angle=[theta])[0, 0]
    rot = np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])
    np.testing.assert_allclose(lab, rot @ root, atol=1e-16)


# --------------------------------------------------------------------------------------
# fits


def test_fit_affine_recovers_q_from_clean_points() -> None:
    rng = np.random.default_rng(2)
    q = rng.uniform(-5, 5, (200, 2))
    s = np.r_[0.0, np.sort(rng.uniform(0, 1, 30)), 1.0]
    # Ground truth from quadrature, not from our own centerline.
    pts = np.array([[quad_point(qi[0], qi[1], si, L) for si in s] for qi in q[:5]])
    np.testing.assert_allclose(fit_affine(pts, L), q[:5], atol=1e-7)
    pts_all = affine_centerline(q, s, L)
    np.testing.assert_allclose(fit_affine(pts_all, L), q, atol=1e-6)


def test_fit_affine_noisy_uneven_points_of_other_length() -> None:
    rng = np.random.default_rng(3)
    q_true = np.array([[1.5, -2.5], [-0.8, 3.0], [2.5, 1.0], [0.0, 0.0]])
    fits = []
    for q in q_true:
        s = np.r_[0.0, np.sort(rng.uniform(0.0, 1.0, 40)), 1.0]
        true_len = L * 1.04  # the body is 4 % longer than the nominal length
        pts = np.array([quad_point(q[0], q[1], si, true_len) for si in s])
        pts += rng.normal(0.0, 0.5e-3, pts.shape)  # 0.5 mm camera noise
        fits.append(fit_affine(pts, L))
    np.testing.assert_allclose(np.array(fits), q_true, atol=0.05)


@pytest.mark.slow  # ~750 adaptive quadratures for the ground truth
@settings(max_examples=15, deadline=None)
@given(
    q1=st.floats(-6.0, 6.0),
    q2=st.floats(-8.0, 8.0),
    n=st.integers(6, 25),
    stretch=st.floats(0.9, 1.1),
    seed=st.integers(0, 2**16),
)
def test_fit_affine_recovers_any_q_property(
    q1: float, q2: float, n: int, stretch: float, seed: int
) -> None:
    rng = np.random.default_rng(seed)
    s = np.sort(rng.uniform(0.0, 1.0, n - 1))
    s = np.r_[s[np.r_[np.diff(s) > 1e-3, s[-1] < 1.0 - 1e-3]], 1.0]  # distinct, ends at the tip
    pts = np.array([quad_point(q1, q2, si, stretch * L) for si in s])
    # A tight curl sampled by a few points: its polyline can be under half the body, which
    # fit_affine refuses by contract (points in millimetres, or not covering the body).
    polyline = np.hypot(*np.diff(np.vstack([[0.0, 0.0], pts]), axis=0).T).sum()
    if not 0.5 <= polyline / L <= 2.0:
        with pytest.raises(ValueError, match="arc length"):
            fit_affine(pts, L)
        return
    np.testing.assert_allclose(fit_affine(pts, L), [q1, q2], atol=1e-7)


def test_fit_affine_lab_points_with_base_angle() -> None:
    q = np.array([[1.0, -2.0], [0.5, 0.7]])
    base = np.array([0.4, -0.3])
    s = np.linspace(0, 1, 25)
    lab = np.array([[quad_point(*qi, si, L, b) for si in s] for qi, b in zip(q, base, strict=True)])
    np.testing.assert_allclose(fit_affine(lab, L, base_angle=base), q, atol=1e-8)


def test_fit_affine_single_frame_and_start() -> None:
    s = np.linspace(0, 1, 20)
    pts = np.array([quad_point(2.0, -1.0, si, L) for si in s])
    q = fit_affine(pts, L, q0=[1.9, -0.9])
    assert q.shape == (2,)
    np.testing.assert_allclose(q, [2.0, -1.0], atol=1e-8)


def test_fit_polynomial_recovers_c_from_the_formula() -> None:
    rng = np.random.default_rng(4)
    c = np.array([0.05, 1.5, -8.0])
    y = np.sort(rng.uniform(0.0, 0.2, 30))
    pts = np.stack((c[0] * y + c[1] * y**2 + c[2] * y**3, y), axis=-1)
    np.testing.assert_allclose(fit_polynomial(pts, L), c, rtol=1e-9)
    # With noise on x of sigma, least squares has covariance sigma^2 (A^T A)^-1: allow 5 sigma.
    sigma = 2e-4
    noisy = pts + np.stack((rng.normal(0.0, sigma, y.size), np.zeros_like(y)), axis=-1)
    a = np.stack((y, y**2, y**3), axis=-1)
    std = sigma * np.sqrt(np.diag(np.linalg.inv(a.T @ a)))
    err = np.abs(fit_polynomial(noisy, L) - c)
    assert np.all(err < 5 * std), (err, std)


def test_fit_polynomial_clamped_fixes_c1_to_zero() -> None:
    c2, c3 = 2.0, -5.0
    y = np.linspace(0.01, 0.2, 25)
    pts = np.stack((c2 * y**2 + c3 * y**3, y), axis=-1)[None]
    c = fit_polynomial(pts, L, clamped=True)
    assert c.shape == (1, 3)
    np.testing.assert_allclose(c[0], [0.0, c2, c3], rtol=1e-10, atol=1e-12)


# --------------------------------------------------------------------------------------
# displacement fields and tips


def test_lateral_displacement_frames_for_a_straight_pitched_body() -> None:
    theta = np.array([0.0, 0.2, -0.4])
    q = np.zeros((3, 2))
    s = np.linspace(0, 1, 5)
    root = lateral_displacement(q, L, n_points=5, frame="root", base_angle=theta)
    lab = lateral_displacement(q, L, n_points=5, frame="lab", base_angle=theta)
    np.testing.assert_allclose(root, 0.0, atol=1e-17)
    np.testing.assert_allclose(lab, -np.sin(theta)[:, None] * s * L, atol=1e-16)


def test_lateral_displacement_polynomial_matches_formula() -> None:
    c = np.array([[0.0, 3.0, 0.0]])
    d = lateral_displacement(c, L, model="polynomial", n_points=4)
    pts = polynomial_centerline(c, np.linspace(0, 1, 4), L)
    np.testing.assert_allclose(d[0], 3.0 * pts[0, :, 1] ** 2, rtol=1e-14)


def test_tip_positions_and_range() -> None:
    q = np.array([[0.5, 0.0], [-0.5, 0.0], [0.0, 0.0]])
    tips = tip_positions(q, L)
    radius = L / 0.5
    np.testing.assert_allclose(tips[0], [-radius * (1 - math.cos(0.5)), radius * math.sin(0.5)])
    assert tip_range(tips[:, 0]) == pytest.approx(2 * radius * (1 - math.cos(0.5)), rel=1e-13)


# --------------------------------------------------------------------------------------
# bad input


@pytest.mark.parametrize(
    "call,match",
    [
        (lambda: affine_centerline([np.nan, 0.0], [0.5], L), "q holds 1 NaN"),
        (lambda: affine_centerline([1.0, 0.0, 0.0], [0.5], L), "q must have a last dimension of 2"),
        (lambda: affine_centerline([1.0, 0.0], [1.5], L), "s must lie in"),
        (lambda: affine_centerline([1e5, 0.0], [0.5], L), "not a tentacle"),
        (lambda: affine_centerline([1.0, 0.0], [[0.5]], L), "s must be 1-D"),
        (lambda: affine_centerline([1.0, 0.0], [0.5], 0.0), "length must be"),
        (lambda: affine_centerline([1.0, 0.0], [0.5], -1.0), "length must be"),
        (lambda: affine_centerline(np.zeros((3, 2)), [0.5], L, np.zeros(4)), "base_angle"),
        (lambda: polynomial_centerline([0, 1, np.inf], [0.5], L), "c holds 1 NaN"),
        (lambda: fit_affine(np.zeros((1, 2)), L), "at least two points"),
        (lambda: fit_affine(np.zeros((5, 3)), L), "points must be"),
        (lambda: fit_affine(np.zeros((5, 2)), L), "zero arc length"),
        (lambda: fit_affine(np.c_[np.zeros(5), np.linspace(0, 220, 5)], L), "in metres"),
        (lambda: fit_polynomial(np.c_[np.linspace(0.01, 0.2, 5), np.zeros(5)], L), "span y"),
        (lambda: lateral_displacement(np.zeros((3, 2)), L, n_points=1), "n_points"),
        (lambda: lateral_displacement(np.zeros((3, 2)), L, frame="world"), "frame"),
        (lambda: lateral_displacement(np.zeros((3, 2)), L, model="spline"), "model"),
        (lambda: tip_range([0.1]), "at least two samples"),
        (lambda: tip_range([0.1, np.nan]), "tip_x holds 1 NaN"),
    ],
)
def test_bad_input_raises_a_named_value_error(call: Callable[[], object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        call()


def test_importing_shape_and_metrics_stays_light() -> None:
    # The twin and the metrics import these modules; torch (and numba, until the first
    # centerline is computed) must stay out of their import path.
    code = (
        "import sys, estimators.shape, estimators.metrics, estimators.types; "
        "print('torch' in sys.modules, 'numba' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]
