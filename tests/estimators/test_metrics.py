"""estimators.metrics against closed forms: TWI of known waves, cycle counts, tip geometry.

TWI closed forms (derivation in docs/shape-and-metrics.md): for
``a cos(kx - wt) + b cos(kx + wt)`` the analytic signal in time is
``e^{iwt} (a e^{-ikx} + b e^{ikx})``, rank one, so the first complex mode is
``v = (a + b) cos kx + i (b - a) sin kx`` and TWI is the ratio of the singular values of
``[(a + b) cos kx, (b - a) sin kx]``. Over whole wavelengths sampled evenly the two columns
are orthogonal with equal norms per unit amplitude, so ``TWI = |a - b| / (a + b)``; a
traveling wave plus a standing wave ``a cos(kx - wt) + b cos kx cos wt`` is the case
``(a + b/2, b/2)``, so ``TWI = a / (a + b)``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.waveform import Waveform
from estimators.metrics import (
    DEFAULT_FIELD,
    DEFAULT_FRAME,
    DEFAULT_SHAPE_SOURCE,
    complex_modes,
    cycle_average,
    cycle_window,
    score_displacement,
    score_trial,
    select_cycles,
    thrust_stats,
    tip_deflection,
    traveling_wave_index,
)
from estimators.types import Scores, ShapeSeries

L = 0.22
F_HZ = 1.3
OMEGA = 2 * math.pi * F_HZ
T_WHOLE = np.arange(1000) * (5.0 / F_HZ) / 1000  # five whole periods, 200 samples each


def two_waves(a: float, b: float, k: float, x: np.ndarray, t: np.ndarray = T_WHOLE) -> np.ndarray:
    """a cos(kx - wt) + b cos(kx + wt): time on axis 0, position on axis 1."""
    return a * np.cos(k * x[None] - OMEGA * t[:, None]) + b * np.cos(
        k * x[None] + OMEGA * t[:, None]
    )


def whole_wavelengths(n: int, wavelengths: int = 1) -> tuple[np.ndarray, float]:
    """n evenly spaced positions over whole wavelengths (endpoint excluded) and k."""
    return np.arange(n) / n, 2 * math.pi * wavelengths


def gram_twi(a: float, b: float, k: float, x: np.ndarray) -> float:
    """Closed form for any window: singular-value ratio of [(a+b) cos kx, (b-a) sin kx]."""
    c, s = (a + b) * np.cos(k * x), (b - a) * np.sin(k * x)
    g = np.array([[c @ c, c @ s], [c @ s, s @ s]])
    lo, hi = np.linalg.eigvalsh(g)
    return math.sqrt(max(lo, 0.0) / hi)


# --------------------------------------------------------------------------------------
# TWI


def test_pure_traveling_wave_has_twi_one() -> None:
    x, k = whole_wavelengths(50)
    assert traveling_wave_index(two_waves(1.0, 0.0, k, x)) == pytest.approx(1.0, abs=1e-12)
    assert traveling_wave_index(two_waves(0.0, 1.0, k, x)) == pytest.approx(1.0, abs=1e-12)


def test_standing_wave_has_twi_zero() -> None:
    x = np.linspace(0, 1, 50)
    field = np.cos(3.0 * x)[None] * np.cos(OMEGA * T_WHOLE)[:, None]
    assert traveling_wave_index(field) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("a,b", [(1.0, 0.3), (0.2, 0.9), (1.0, 1.0), (0.5, 0.05)])
def test_two_opposite_waves_give_the_closed_form(a: float, b: float) -> None:
    x, k = whole_wavelengths(40, wavelengths=2)
    got = traveling_wave_index(two_waves(a, b, k, x))
    assert got == pytest.approx(abs(a - b) / (a + b), abs=1e-12)


@pytest.mark.parametrize("a,b", [(1.0, 0.5), (0.3, 1.0), (1.0, 0.0)])
def test_traveling_plus_standing_gives_a_over_a_plus_b(a: float, b: float) -> None:
    x, k = whole_wavelengths(64)
    wt, kx = OMEGA * T_WHOLE[:, None], k * x[None]
    field = a * np.cos(kx - wt) + b * np.cos(kx) * np.cos(wt)
    assert traveling_wave_index(field) == pytest.approx(a / (a + b), abs=1e-12)


@pytest.mark.parametrize("k", [1.0, 3.0, 7.5])
def test_partial_wavelength_window_matches_the_gram_closed_form(k: float) -> None:
    x = np.linspace(0, 1, 37)
    for a, b in [(1.0, 0.0), (1.0, 0.4)]:
        assert traveling_wave_index(two_waves(a, b, k, x)) == pytest.approx(
            gram_twi(a, b, k, x), abs=1e-12
        )


@settings(max_examples=30, deadline=None)
@given(
    a=st.floats(0.05, 2.0),
    b=st.floats(0.0, 2.0),
    scale=st.floats(1e-6, 1e3),
    offset=st.floats(-1.0, 1.0),
)
def test_twi_ignores_scale_and_offsets(a: float, b: float, scale: float, offset: float) -> None:
    x, k = whole_wavelengths(30)
    field = two_waves(a, b, k, x)
    expected = abs(a - b) / (a + b)
    moved = scale * field + offset * (1.0 + x)[None]  # each point's mean is removed
    assert traveling_wave_index(moved) == pytest.approx(expected, abs=1e-9)


def test_twi_does_not_depend_on_spatial_sampling_density() -> None:
    # Whole wavelengths: exactly the same value at every density.
    t_short = np.arange(200) * (2.0 / F_HZ) / 200  # two whole periods
    for n in (12, 50, 150):
        x, k = whole_wavelengths(n)
        got = traveling_wave_index(two_waves(1.0, 0.4, k, x, t_short))
        assert got == pytest.approx(3 / 7, abs=1e-12)
    # A partial wavelength: converges to the continuum value, whose Gram entries are
    # int cos^2 = 1/2 + sin 2k / 4k, int sin^2 = 1/2 - sin 2k / 4k, int sin cos = sin^2 k / 2k.
    k, a, b = 3.0, 1.0, 0.4
    cc, ss = 0.5 + math.sin(2 * k) / (4 * k), 0.5 - math.sin(2 * k) / (4 * k)
    cs = math.sin(k) ** 2 / (2 * k)
    g = np.array(
        [[(a + b) ** 2 * cc, (a + b) * (b - a) * cs], [(a + b) * (b - a) * cs, (b - a) ** 2 * ss]]
    )
    lo, hi = np.linalg.eigvalsh(g)
    continuum = math.sqrt(lo / hi)
    for n in (25, 50, 100):
        x = (np.arange(n) + 0.5) / n  # midpoint sampling: O(1/n^2) from the integral
        got = traveling_wave_index(two_waves(a, b, k, x, t_short))
        assert abs(got - continuum) < 0.05 / n**2


def test_complex_modes_split_standing_and_traveling_parts() -> None:
    x, k = whole_wavelengths(48)
    a, b = 1.0, 0.25
    modes = complex_modes(two_waves(a, b, k, x))
    twi = (a - b) / (a + b)
    assert modes.twi == pytest.approx(twi, abs=1e-12)
    assert np.linalg.norm(modes.mode) == pytest.approx(1.0)
    major, minor = 1 / math.sqrt(1 + twi**2), twi / math.sqrt(1 + twi**2)  # a^2 + b^2 = 1
    assert np.linalg.norm(modes.standing) == pytest.approx(major - minor, abs=1e-12)
    assert np.linalg.norm(modes.traveling, axis=1) == pytest.approx([minor, minor], abs=1e-12)
    assert modes.energy_fraction == pytest.approx(1.0, abs=1e-12)  # a rank-one field
    # The first mode reconstructs the field: Re(c(t) v) = field minus its mean.
    recon = (np.outer(modes.modal_coordinate, modes.mode)).real
    field = two_waves(a, b, k, x)
    np.testing.assert_allclose(recon, field - field.mean(axis=0), atol=1e-12)


# --------------------------------------------------------------------------------------
# tip and thrust


def test_tip_deflection_closed_form() -> None:
    tip_x = 0.05 * np.sin(np.linspace(0, 2 * np.pi, 101))
    assert tip_deflection(tip_x, L) == pytest.approx(math.atan(0.1 / (2 * L)), rel=1e-12)


def test_cycle_average_reproduces_a_periodic_signal_and_cancels_what_is_not() -> None:
    # x = a sin(wt) + b cos(2wt + 0.4) repeats every cycle; a component at f/2 alternates
    # sign from cycle to cycle and so averages to zero over an even number of cycles.
    f, fs, a, b = 1.3, 100.0, 0.03, 0.01
    t = np.arange(int(10 / f * fs)) / fs
    periodic = a * np.sin(OMEGA * t) + b * np.cos(2 * OMEGA * t + 0.4)
    alternating = 0.02 * np.sin(0.5 * OMEGA * t + 0.3)
    window = cycle_window(t, f, 2, 6)
    avg = cycle_average(t, np.stack((periodic, periodic + alternating), axis=-1), f, window)
    phases = window.start_s + np.arange(avg.shape[0]) / (avg.shape[0] * f)
    expected = a * np.sin(OMEGA * phases) + b * np.cos(2 * OMEGA * phases + 0.4)
    assert avg.shape[0] >= 256
    np.testing.assert_allclose(avg[:, 0], expected, atol=2e-6)
    np.testing.assert_allclose(avg[:, 1], expected, atol=2e-6)
    # The raw range sees the alternating part; the average cycle's range does not.
    fine = np.linspace(0.0, 1.0 / f, 20001)
    true_range = np.ptp(a * np.sin(OMEGA * fine) + b * np.cos(2 * OMEGA * fine + 0.4))
    assert np.ptp(avg[:, 1]) == pytest.approx(true_range, rel=1e-4)
    assert np.ptp((periodic + alternating)[window.mask(t)]) > 1.3 * true_range


def test_tip_deflection_on_the_average_cycle_is_not_widened_by_noise() -> None:
    # A noisy tip: the raw samples' range grows with the noise's extremes; the average
    # cycle's range stays at the noise-free value (within noise / sqrt(cycles)).
    f, fs, cycles, peak = 1.0, 100.0, 8, 0.02
    t = np.arange(int((cycles + 1) / f * fs)) / fs
    q1 = peak * np.sin(OMEGA / F_HZ * f * t)
    noisy = q1 + np.random.default_rng(3).normal(0.0, 0.1 * peak, t.size)
    q = np.stack((noisy, np.zeros_like(t)), axis=-1)
    scores = score_trial(_shape(q, np.zeros_like(t), t), t, np.zeros_like(t), f, 1, cycles)
    # Small-curvature arc: the tip's x is -L q1 / 2, so the true range is L * peak.
    true_tip = math.atan(L * peak / (2 * L))
    assert scores.tip_deflection_rad == pytest.approx(true_tip, rel=0.05)
    raw = score_displacement(
        t,
        np.stack((np.zeros_like(t), -L * noisy / 2), axis=-1),
        L,
        t,
        np.zeros_like(t),
        f,
        1,
        cycles,
        frame="root",
        shape_source="affine",
    )
    assert raw.tip_deflection_rad == pytest.approx(scores.tip_deflection_rad, rel=1e-3)
    assert math.atan(np.ptp(-L * noisy[select_cycles(t, f, 1, cycles)] / 2) / (2 * L)) > (
        1.2 * true_tip
    )


def test_thrust_stats_over_whole_cycles() -> None:
    t = np.arange(400) / 100.0  # 4 s at 100 Hz: four whole 1 Hz cycles
    thrust = 0.12 + 0.05 * np.sin(2 * np.pi * t)
    mean, std = thrust_stats(thrust)
    assert mean == pytest.approx(0.12, abs=1e-15)
    assert std == pytest.approx(0.05 / math.sqrt(2) * math.sqrt(400 / 399), rel=1e-12)


# --------------------------------------------------------------------------------------
# cycle selection


def test_select_cycles_picks_whole_cycles_after_warmup() -> None:
    t = np.arange(300) / 100.0  # 3 s at 100 Hz; 2 Hz -> six cycles
    mask = select_cycles(t, 2.0, warmup_cycles=2)
    assert mask.sum() == 200 and t[mask][0] == pytest.approx(1.0) and t[mask][-1] < 3.0
    mask3 = select_cycles(t, 2.0, warmup_cycles=2, measured_cycles=3)
    assert mask3.sum() == 150 and t[mask3][-1] == pytest.approx(2.49)
    # A triangle wave over whole cycles averages to its offset (an independent check).
    wave = Waveform(frequency_hz=2.0, amplitude_rad=0.4, offset_rad=0.1)
    assert wave.angle(t[mask]).mean() == pytest.approx(0.1, abs=1e-12)


def test_select_cycles_with_jitter_late_start_and_phase() -> None:
    rng = np.random.default_rng(5)
    t = np.arange(0.013, 4.0, 0.005) + rng.uniform(-1e-4, 1e-4, 798)
    w = cycle_window(t, 1.5, warmup_cycles=1, phase0_s=0.1)
    # Cycles start at 0.1 + k/1.5; after one warm-up: 0.7667 ... the record ends near 4.0.
    assert w.start_s == pytest.approx(0.1 + 1 / 1.5)
    assert w.n_cycles == math.floor((4.0 - w.start_s) * 1.5)
    late = cycle_window(t + 0.8, 1.5, warmup_cycles=0)  # starts mid-cycle: skip to 4/3 s
    assert late.start_s == pytest.approx(2 / 1.5)


def test_a_record_starting_one_sample_late_still_holds_its_first_cycle() -> None:
    t = 0.004 + np.arange(400) / 100.0  # first sample 4 ms after the wave starts
    w = cycle_window(t, 1.0, warmup_cycles=0)
    assert (w.start_s, w.n_cycles) == (0.0, 4)
    assert select_cycles(t, 1.0, 0).sum() == 400


@settings(max_examples=60, deadline=None)
@given(
    f=st.floats(0.3, 6.0),
    fs=st.floats(40.0, 1000.0),
    warmup=st.integers(0, 3),
    total=st.integers(2, 12),
    measured=st.one_of(st.none(), st.integers(1, 12)),
)
def test_select_cycles_counts_whole_cycles_property(
    f: float, fs: float, warmup: int, total: int, measured: int | None
) -> None:
    # A record of exactly `total` whole cycles: every sample at fs in [0, total/f).
    t = np.arange(math.ceil(total / f * fs - 1e-9)) / fs
    avail = total - warmup
    expected = avail if measured is None else min(avail, measured)
    if expected < 1:
        with pytest.raises(ValueError, match="no whole steady-state cycle"):
            select_cycles(t, f, warmup, measured)
        return
    w = cycle_window(t, f, warmup, measured)
    assert w.n_cycles == expected
    assert w.start_s == pytest.approx(warmup / f)
    picked = t[w.mask(t)]
    # Every selected sample lies in the window, and the window holds n*T*fs samples (+-1).
    assert picked[0] >= warmup / f - 1e-9 and picked[-1] < (warmup + expected) / f
    assert abs(picked.size - expected / f * fs) <= 1.0 + 1e-9


def test_select_cycles_rejects_records_without_a_whole_cycle() -> None:
    t = np.arange(150) / 100.0  # 1.5 s
    with pytest.raises(ValueError, match="no whole steady-state cycle"):
        select_cycles(t, 1.0, warmup_cycles=1)
    assert select_cycles(t, 1.0, warmup_cycles=0).sum() == 100


# --------------------------------------------------------------------------------------
# scoring a trial


def _shape(coords: np.ndarray, base: np.ndarray, t: np.ndarray) -> ShapeSeries:
    return ShapeSeries(t_s=t, model="affine", coords=coords, length_m=L, base_angle_rad=base)


def test_score_trial_constant_curvature_oscillation() -> None:
    f, fs, cycles = 1.25, 120.0, 6
    t = np.arange(int(cycles / f * fs)) / fs
    amp = 0.8
    q = np.stack((amp * np.sin(2 * np.pi * f * t), np.zeros_like(t)), axis=-1)
    thrust = 0.02 + 0.01 * np.cos(2 * np.pi * f * t)
    scores = score_trial(_shape(q, np.zeros_like(t), t), t, thrust, f, 2, 4, frame="root")
    assert isinstance(scores, Scores) and scores.n_cycles == 4
    # Tip of a circular arc of angle q1: x = -(L/q1)(1 - cos q1); range is twice the peak.
    peak = L * (1 - math.cos(amp)) / amp
    assert scores.tip_range_m == pytest.approx(2 * peak, rel=1e-4)  # sampled near the peak
    assert scores.tip_deflection_rad == pytest.approx(math.atan(peak / L), rel=1e-4)
    # Every point moves in phase with q1 (odd harmonics only): a standing wave.
    assert scores.twi == pytest.approx(0.0, abs=1e-9)
    assert scores.thrust_mean_n == pytest.approx(0.02, abs=1e-12)
    assert (scores.frame, scores.shape_source) == ("root", "affine")


def test_score_trial_lab_frame_of_a_straight_pitched_body() -> None:
    f, fs = 2.0, 200.0
    t = np.arange(int(5 / f * fs)) / fs
    theta = 0.3 * np.sin(2 * np.pi * f * t)
    shape = _shape(np.zeros((t.size, 2)), theta, t)
    scores = score_trial(shape, t, np.zeros_like(t), f, 1, 3, frame="lab", tip_frame="lab")
    assert scores.tip_range_m == pytest.approx(2 * L * math.sin(0.3), rel=1e-9)
    assert scores.tip_deflection_rad == pytest.approx(math.atan(math.sin(0.3)), rel=1e-9)
    assert scores.twi == pytest.approx(0.0, abs=1e-9)
    # The project's default takes the tip in the root frame, where a rigid body's tip is still.
    default = score_trial(shape, t, np.zeros_like(t), f, 1, 3)
    assert (default.frame, default.tip_frame) == ("lab", "root")
    assert default.twi == pytest.approx(0.0, abs=1e-9)
    assert default.tip_range_m == pytest.approx(0.0, abs=1e-15)
    # In the root's own frame a rigid body does not move: no wave, and no silent NaN.
    with pytest.raises(ValueError, match="does not vary"):
        score_trial(_shape(np.zeros((t.size, 2)), theta, t), t, t, f, 1, 3, frame="root")


def test_score_trial_small_traveling_shape_matches_linear_theory() -> None:
    # q1 = e sin wt, q2 = 3e cos wt with e tiny: x(s) ~ -L (q1 s^2/2 + q2 s^3/6), so the
    # analytic signal is e^{iwt} L e (i s^2/2 - 3 s^3/6) and TWI is the singular-value
    # ratio of [s^2/2, s^3/2] sampled at the 50 points.
    f, fs, e = 1.0, 100.0, 1e-5
    t = np.arange(500) / fs
    q = np.stack((e * np.sin(2 * np.pi * f * t), 3 * e * np.cos(2 * np.pi * f * t)), axis=-1)
    shape = _shape(q, np.zeros_like(t), t)
    scores = score_trial(shape, t, np.zeros_like(t), f, 1, None, field="displacement")
    s = np.linspace(0, 1, 50)
    sv = np.linalg.svd(np.stack((s**2 / 2, s**3 / 2), axis=1), compute_uv=False)
    assert scores.n_cycles == 4
    assert scores.twi == pytest.approx(sv[1] / sv[0], abs=1e-6)
    # Its tangent angle q1 s + q2 s^2/2 is exactly linear in q: the shapes [s/2, 3 s^2/4].
    angle = score_trial(shape, t, np.zeros_like(t), f, 1, None, field="angle")
    sv = np.linalg.svd(np.stack((s / 2, 3 * s**2 / 4), axis=1), compute_uv=False)
    assert (angle.field, angle.twi) == ("angle", pytest.approx(sv[1] / sv[0], abs=1e-9))


def test_score_displacement_body_source_and_separate_thrust_clock() -> None:
    x, k = whole_wavelengths(20)
    t = T_WHOLE
    thrust_t = np.arange(0, 5.0 / F_HZ, 1 / 1000.0)
    s = score_displacement(
        t, two_waves(1.0, 0.0, k, x), L, thrust_t, np.full(thrust_t.size, 0.3), F_HZ, 1, 3,
        frame="lab", shape_source="body",
    )  # fmt: skip
    assert s.twi == pytest.approx(1.0, abs=1e-9) and s.n_cycles == 3
    assert (s.frame, s.shape_source, s.thrust_mean_n) == ("lab", "body", pytest.approx(0.3))


def test_default_definitions_are_valid_choices() -> None:
    assert DEFAULT_FRAME in ("root", "lab")
    assert DEFAULT_SHAPE_SOURCE in ("affine", "body")
    assert DEFAULT_FIELD in ("displacement", "angle", "curvature")


# --------------------------------------------------------------------------------------
# bad input

_T = np.arange(200) / 100.0
_FIELD = np.cos(np.arange(200)[:, None] / 10.0 + np.arange(5)[None])


@pytest.mark.parametrize(
    "call,match",
    [
        (lambda: traveling_wave_index(np.zeros(10)), "2-D"),
        (lambda: traveling_wave_index(np.where(_FIELD > 0.99, np.nan, _FIELD)), "NaN"),
        (lambda: traveling_wave_index(_FIELD[:, :1]), "at least two points"),
        (lambda: traveling_wave_index(_FIELD[:3]), "at least four samples"),
        (lambda: traveling_wave_index(np.ones((50, 4))), "does not vary"),
        (lambda: tip_deflection([0.0, 0.1], 0.0), "length must be"),
        (lambda: tip_deflection([0.0, np.inf], L), "tip_x holds"),
        (lambda: thrust_stats([0.1]), "thrust_n needs at least two"),
        (lambda: select_cycles(_T, 0.0, 1), "frequency_hz"),
        (lambda: select_cycles(_T, 1.0, -1), "warmup_cycles"),
        (lambda: select_cycles(_T, 1.0, 0, 0), "measured_cycles"),
        (lambda: select_cycles(_T[::-1], 1.0, 0), "strictly increasing"),
        (lambda: select_cycles(_T, 1.0, 3), "no whole steady-state cycle"),
        (lambda: score_displacement(_T, _FIELD[:-1], L, _T, _T, 1.0, 0, frame="root",
                                    shape_source="body"), "displacement must be"),
        (lambda: score_displacement(_T, _FIELD, L, _T, _T[:-1], 1.0, 0, frame="root",
                                    shape_source="body"), "thrust_n must be"),
        (lambda: score_trial("q", _T, _T, 1.0, 0, None), "ShapeSeries"),
        (lambda: ShapeSeries(_T, "affine", np.zeros((200, 3)), L, np.zeros(200)), "coords"),
        (lambda: ShapeSeries(_T, "spline", np.zeros((200, 2)), L, np.zeros(200)), "model"),
        (lambda: ShapeSeries(_T, "affine", np.zeros((200, 2)), -1.0, np.zeros(200)), "length_m"),
        (lambda: ShapeSeries(_T, "affine", np.full((200, 2), np.nan), L, np.zeros(200)), "NaN"),
    ],
)  # fmt: skip
def test_bad_input_raises_a_named_value_error(call: Callable[[], object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        call()
