"""The TWI of the tangent-angle and curvature fields against closed forms.

A traveling wave in alpha(s, t) built from two orthogonal shapes of equal norm in the
affine model's span {1, s, s^2} scores 1; one shape alone (a standing wave) scores 0. A
rigid pitching of the root adds the same angle b cos(wt + phi) at every point: for shapes
u1, u2 that are orthogonal to the constant and of RMS 1 over the sampled points, the
analytic signal is e^{iwt} (a (u1 - i u2) + b e^{i phi} 1), the Gram matrix of its real
and imaginary parts is a^2 I + b^2 (cos phi, sin phi)^T (cos phi, sin phi) (in RMS units),
with eigenvalues a^2 and a^2 + b^2, so TWI = a / sqrt(a^2 + b^2) whatever phi.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from estimators.fields import curvature, metric_field, tangent_angle
from estimators.metrics import score_trial, traveling_wave_index
from estimators.shape import affine_centerline, polynomial_centerline
from estimators.types import ShapeSeries

L = 0.22
N = 50
S = np.linspace(0.0, 1.0, N)
F_HZ, FS = 1.0, 100.0
T = np.arange(int(5 * FS / F_HZ)) / FS  # five whole cycles
W = 2 * np.pi * F_HZ


def _orthonormal_shapes() -> np.ndarray:
    """Coefficients (c0, c1, c2) of u1, u2 in {1, s, s^2}: orthogonal to the constant and to
    each other over the N sampled points, RMS 1 each (Gram-Schmidt, discrete mean)."""
    basis = np.stack((np.ones(N), S, S * S))  # rows: 1, s, s^2 sampled
    coeffs = np.eye(3)
    shapes, out = [basis[0] / np.sqrt(np.mean(basis[0] ** 2))], [coeffs[0]]
    for k in (1, 2):
        v, c = basis[k].copy(), coeffs[k].copy()
        for u, cu in zip(shapes, out, strict=True):
            proj = np.mean(v * u)
            v, c = v - proj * u, c - proj * cu
        rms = np.sqrt(np.mean(v * v))
        shapes.append(v / rms)
        out.append(c / rms)
    return np.array(out[1:])  # u1, u2 (both orthogonal to the constant)


def _affine_wave(a: float, standing_only: bool, b: float, phi: float) -> tuple[np.ndarray, ...]:
    """(q (t, 2), base (t,)) whose lab-frame alpha is a [u1 cos wt + u2 sin wt] (or only the
    u1 term) plus the rigid pitching b cos(wt + phi)."""
    (u1, u2) = _orthonormal_shapes()
    c = a * np.cos(W * T)[:, None] * u1
    if not standing_only:
        c = c + a * np.sin(W * T)[:, None] * u2
    base = c[:, 0] + b * np.cos(W * T + phi)
    q = np.stack((c[:, 1], 2.0 * c[:, 2]), axis=-1)  # alpha = base + q1 s + q2 s^2 / 2
    return q, base


def _score(q: np.ndarray, base: np.ndarray, field: str, frame: str) -> float:
    shape = ShapeSeries(t_s=T, model="affine", coords=q, length_m=L, base_angle_rad=base)
    scores = score_trial(shape, T, np.zeros_like(T), F_HZ, 1, None, frame=frame, field=field)
    assert (scores.field, scores.frame) == (field, frame)
    return scores.twi


def test_a_traveling_wave_in_alpha_has_twi_one() -> None:
    q, base = _affine_wave(0.4, standing_only=False, b=0.0, phi=0.0)
    assert _score(q, base, "angle", "lab") == pytest.approx(1.0, abs=1e-9)


def test_a_standing_wave_in_alpha_has_twi_zero() -> None:
    q, base = _affine_wave(0.4, standing_only=True, b=0.0, phi=0.0)
    assert _score(q, base, "angle", "lab") == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("b_over_a", [0.25, 1.0, 3.0])
@pytest.mark.parametrize("phi", [0.0, 0.7, math.pi / 2])
def test_rigid_pitching_adds_a_uniform_standing_component(b_over_a: float, phi: float) -> None:
    a = 0.3
    q, base = _affine_wave(a, standing_only=False, b=a * b_over_a, phi=phi)
    expected = 1.0 / math.sqrt(1.0 + b_over_a**2)  # a / sqrt(a^2 + b^2)
    assert _score(q, base, "angle", "lab") == pytest.approx(expected, abs=1e-9)


def test_the_root_frame_and_the_curvature_do_not_see_the_pitching() -> None:
    a = 0.3
    still_q, still_base = _affine_wave(a, standing_only=False, b=0.0, phi=0.0)
    q, base = _affine_wave(a, standing_only=False, b=2 * a, phi=0.4)
    # Root frame: alpha - alpha(0), i.e. the shapes u - u(0); curvature: u' = c1 + 2 c2 s.
    u1, u2 = _orthonormal_shapes()
    for field, shapes in (
        ("angle", [u[1] * S + u[2] * S * S for u in (u1, u2)]),
        ("curvature", [u[1] + 2.0 * u[2] * S for u in (u1, u2)]),
    ):
        sv = np.linalg.svd(np.stack(shapes, axis=1), compute_uv=False)
        expected = sv[1] / sv[0]  # e^{iwt}(v1 - i v2): TWI is the singular-value ratio
        for frame in ("root", "lab") if field == "curvature" else ("root",):
            assert _score(q, base, field, frame) == pytest.approx(expected, abs=1e-9)
            assert _score(still_q, still_base, field, frame) == pytest.approx(expected, abs=1e-9)


def test_affine_angle_and_curvature_follow_the_centerline() -> None:
    # The tangent angle is the direction of the centerline (alpha from +y toward -x), the
    # curvature its rate along the normalised arc, in the lab frame with a base angle.
    q = np.array([[1.3, -2.1], [-0.4, 3.0]])
    base = np.array([0.2, -0.5])
    h = 1e-6
    s = np.linspace(0.05, 0.95, 7)
    ahead = affine_centerline(q, s + h, L, base)
    behind = affine_centerline(q, s - h, L, base)
    d = ahead - behind
    direction = np.arctan2(-d[..., 0], d[..., 1])
    alpha = tangent_angle(q, L, "affine", N, "lab", base)
    expected = base[:, None] + q[:, :1] * S + 0.5 * q[:, 1:] * S * S
    assert alpha == pytest.approx(expected, abs=1e-15)
    at_s = base[:, None] + q[:, :1] * s + 0.5 * q[:, 1:] * s * s
    assert direction == pytest.approx(at_s, abs=1e-7)
    assert curvature(q, L) == pytest.approx(q[:, :1] + q[:, 1:] * S, abs=1e-15)


def test_cubic_angle_and_curvature_closed_forms() -> None:
    # A straight tilted line x = c1 y: alpha = -atan(c1) everywhere, no curvature.
    line = np.array([[0.5, 0.0, 0.0]])
    assert tangent_angle(line, L, "polynomial") == pytest.approx(
        np.full((1, N), -math.atan(0.5)), abs=1e-12
    )
    assert curvature(line, L, "polynomial") == pytest.approx(np.zeros((1, N)), abs=1e-12)
    # A parabola x = c2 y^2: at the point with height y, alpha = -atan(2 c2 y) and the
    # curvature is -2 c2 / (1 + 4 c2^2 y^2)^(3/2) per metre (times L per body length).
    c2 = 3.0
    parabola = np.array([[0.0, c2, 0.0]])
    y = polynomial_centerline(parabola, S, L)[0, :, 1]
    alpha = tangent_angle(parabola, L, "polynomial", N, "lab", 0.3)
    assert alpha[0] == pytest.approx(0.3 - np.arctan(2 * c2 * y), abs=1e-10)
    kappa = curvature(parabola, L, "polynomial")
    assert kappa[0] == pytest.approx(-L * 2 * c2 / (1 + 4 * c2**2 * y**2) ** 1.5, rel=1e-9)


def test_metric_field_dispatches_and_rejects_unknown_fields() -> None:
    q, base = _affine_wave(0.4, standing_only=False, b=0.1, phi=0.0)
    disp = metric_field(q, L, "affine", "displacement", N, "lab", base)
    assert disp.shape == (T.size, N)
    assert traveling_wave_index(disp) < 1.0
    with pytest.raises(ValueError, match="field must be one of"):
        metric_field(q, L, "affine", "pressure", N, "lab", base)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="frame must be"):
        metric_field(q, L, "affine", "angle", N, "tank", base)  # type: ignore[arg-type]


def test_stored_scores_name_their_field() -> None:
    q, base = _affine_wave(0.4, standing_only=False, b=0.0, phi=0.0)
    shape = ShapeSeries(t_s=T, model="affine", coords=q, length_m=L, base_angle_rad=base)
    scores = score_trial(shape, T, np.zeros_like(T), F_HZ, 1, None, field="angle")
    assert scores.as_dict()["field"] == "angle"


# --------------------------------------------------------------------------------------
# the twin's candidates and the sweep's option


def test_the_twin_scores_every_field_and_a_still_body_has_no_wave() -> None:
    from drivers.sim.twin import Twin
    from drivers.sim.twin_metrics import FIELDS, FRAMES, SHAPE_SOURCES, twi_key

    twin = Twin.from_preset("dragonskin")
    moving = twin.true_metrics(0.4 * twin.params.f0_hz, math.radians(20), measured_cycles=2)
    still = twin.true_metrics(0.4 * twin.params.f0_hz, 0.0, measured_cycles=2)
    keys = {twi_key(f, fr, src) for f in FIELDS for fr in FRAMES for src in SHAPE_SOURCES}
    assert len(keys) == 10  # the curvature is one key per source, whatever the frame
    for key in keys:
        assert 0.0 < moving[key] <= 1.0, key
        assert still[key] == 0.0, key
    # The affine fit of the body carries its tangent angle: the lab-frame TWIs agree.
    assert moving["twi_angle_lab_affine"] == pytest.approx(moving["twi_angle_lab_body"], abs=0.05)


def test_cli_sweep_takes_the_twi_field_and_frame() -> None:
    import json

    from typer.testing import CliRunner

    from orchestrator.cli import app, main

    args = ["twin", "sweep", "--amplitudes", "20", "--ratios", "0.4", "--json"]
    result = CliRunner().invoke(app, [*args, "--twi-field", "angle", "--twi-frame", "root"])
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    assert (doc["twi_field"], doc["twi_frame"]) == ("angle", "root")
    from drivers.sim.twin import Twin

    truth = Twin.from_preset("dragonskin").true_metrics(0.4 * 3.2, math.radians(20))
    assert doc["rows"][0]["twi"] == pytest.approx(truth["twi_angle_root_affine"], abs=1e-12)
    for bad in (["--twi-field", "pressure"], ["--twi-frame", "tank"]):
        with pytest.raises(SystemExit) as exc:
            main([*args, *bad])
        assert exc.value.code == 2
