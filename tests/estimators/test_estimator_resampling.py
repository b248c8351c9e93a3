"""Resampling between clocks, checked against closed-form signals."""

from __future__ import annotations

import numpy as np
import pytest

from estimators.resampling import interpolate_labels, rate_ratio, resample_to_rate


def _sine(t: np.ndarray, f: float, a: float = 1.0) -> np.ndarray:
    return a * np.sin(2 * np.pi * f * t + 0.3)


def test_sinusoid_survives_decimation_on_the_new_clock() -> None:
    t = np.arange(10_000) / 1000.0
    x = np.stack([101.3 + _sine(t, 3.0), 100.0 + _sine(t, 1.1, 0.5)], axis=1)
    t_out, y = resample_to_rate(t, x, 1000.0, 100.0)
    np.testing.assert_allclose(np.diff(t_out), 0.01, atol=1e-12)
    assert t_out[0] == 0.0 and t_out[-1] <= t[-1]
    truth = np.stack([101.3 + _sine(t_out, 3.0), 100.0 + _sine(t_out, 1.1, 0.5)], axis=1)
    inner = slice(20, -20)  # the FIR's edge transient spans ~10 output samples
    np.testing.assert_allclose(y[inner], truth[inner], atol=2e-3)
    np.testing.assert_allclose(y, truth, atol=0.05)  # edges padded along a line: no ringing


def test_content_above_the_new_nyquist_is_removed_not_aliased() -> None:
    t = np.arange(5_000) / 1000.0
    # 130 Hz would alias to 30 Hz at 100 Hz sampling if it were not filtered out first.
    x = (_sine(t, 2.0) + _sine(t, 130.0, 0.5))[:, None]
    t_out, y = resample_to_rate(t, x, 1000.0, 100.0)
    err = y[20:-20, 0] - _sine(t_out[20:-20], 2.0)
    assert np.max(np.abs(err)) < 0.01 * 0.5


def test_dropped_frames_and_jitter_are_bridged() -> None:
    rng = np.random.default_rng(4)
    t = np.arange(4_000) / 1000.0
    keep = np.ones(t.size, dtype=bool)
    keep[rng.choice(np.arange(100, 3_900), 40, replace=False)] = False
    tj = t[keep] + rng.uniform(-5e-5, 5e-5, keep.sum())
    t_out, y = resample_to_rate(tj, _sine(tj, 2.5)[:, None], 1000.0, 100.0)
    np.testing.assert_allclose(y[20:-20, 0], _sine(t_out[20:-20], 2.5), atol=5e-3)


@pytest.mark.parametrize(
    "source,target,match",
    [
        (60.0, 100.0, "below the estimator"),
        (997.3, 100.0, "cannot be resampled"),
        (0.0, 100.0, "sample_rate_hz"),
        (float("nan"), 100.0, "sample_rate_hz"),
    ],
)
def test_rates_that_cannot_be_resampled_are_refused(
    source: float, target: float, match: str
) -> None:
    with pytest.raises(ValueError, match=match):
        rate_ratio(source, target)


def test_rational_ratios_are_found() -> None:
    assert rate_ratio(1000.0, 100.0) == (1, 10)
    assert rate_ratio(1000.0, 60.0) == (3, 50)
    assert rate_ratio(100.0, 100.0) == (1, 1)


def test_declared_rate_contradicting_timestamps_is_refused() -> None:
    t = np.arange(1_000) / 500.0  # really 500 Hz
    with pytest.raises(ValueError, match="disagrees with the timestamps"):
        resample_to_rate(t, np.zeros((1_000, 3)), 1000.0, 100.0)


def test_long_gap_and_nan_are_refused() -> None:
    t = np.concatenate([np.arange(500), np.arange(600, 1_000)]) / 1000.0
    with pytest.raises(ValueError, match="gap"):
        resample_to_rate(t, np.zeros((t.size, 3)), 1000.0, 100.0)
    t = np.arange(1_000) / 1000.0
    x = np.zeros((1_000, 3))
    x[10, 1] = np.nan
    with pytest.raises(ValueError, match="finite"):
        resample_to_rate(t, x, 1000.0, 100.0)


def test_labels_interpolate_cubically_and_respect_invalid_frames() -> None:
    t_label = np.arange(600) / 60.0
    labels = np.stack([_sine(t_label, 4.0), _sine(t_label, 1.0)], axis=1)
    valid = np.ones(600, dtype=bool)
    valid[300:306] = False
    labels[300:306] = np.nan  # invalid frames may hold NaN
    t_target = np.arange(0, 9.99, 0.01)
    out, usable = interpolate_labels(t_label, labels, valid, t_target)
    truth = np.stack([_sine(t_target, 4.0), _sine(t_target, 1.0)], axis=1)
    gap = (t_target > t_label[299]) & (t_target < t_label[306])
    assert not usable[gap].any()
    assert usable[~gap & (t_target <= t_label[-1])].all()
    # A 4 Hz swing at 60 fps: linear interpolation would err by up to ~2%; cubic by < 0.1%.
    np.testing.assert_allclose(out[usable], truth[usable], atol=1e-3)
