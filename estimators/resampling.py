"""Moving signals between the sensor clock, the estimator clock and the camera clock.

The estimator runs at its own reduced rate (stored in its checkpoint). Pressures come at the
sensor rate (1 kHz on the rig), labels at the camera rate (60 fps). This module is numpy and
scipy only, so callers that do not need torch can use it.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import CubicSpline

# Timestamps whose median step differs from 1/sample_rate_hz by more than this are refused:
# the declared rate and the device clock disagree, so neither can be trusted.
_RATE_TOLERANCE = 0.01
# A gap of more than this many nominal samples cannot be bridged by interpolation.
_MAX_GAP_SAMPLES = 20
# The largest polyphase factor accepted: a rate ratio needing more is "cannot be resampled".
_MAX_FACTOR = 100


def rate_ratio(source_hz: float, target_hz: float) -> tuple[int, int]:
    """(up, down) with target/source = up/down exactly (within 1e-9), or a ValueError."""
    if not (np.isfinite(source_hz) and source_hz > 0):
        raise ValueError(f"sample_rate_hz must be a positive finite number, got {source_hz!r}")
    if not (np.isfinite(target_hz) and target_hz > 0):
        raise ValueError(f"estimator rate must be a positive finite number, got {target_hz!r}")
    if source_hz < target_hz:
        raise ValueError(
            f"sample_rate_hz {source_hz:g} Hz is below the estimator's rate {target_hz:g} Hz: "
            "the recording cannot be resampled without inventing information"
        )
    frac = Fraction(target_hz / source_hz).limit_denominator(_MAX_FACTOR)
    if abs(float(frac) - target_hz / source_hz) > 1e-9 * target_hz / source_hz:
        raise ValueError(
            f"sample_rate_hz {source_hz:g} Hz cannot be resampled to the estimator's "
            f"{target_hz:g} Hz (the ratio is not a fraction with terms <= {_MAX_FACTOR})"
        )
    return frac.numerator, frac.denominator


def to_uniform_grid(
    t_s: NDArray[np.float64], values: NDArray[np.float64], sample_rate_hz: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Put samples with device timestamps onto an exact grid ``t0 + k / sample_rate_hz``.

    Real streams jitter and drop frames; short gaps are bridged by linear interpolation.
    Refused: non-increasing timestamps, a rate the timestamps contradict, long gaps.
    """
    t = np.asarray(t_s, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    if t.ndim != 1 or t.shape[0] < 2:
        raise ValueError(f"t_s must be 1-D with at least 2 samples, got shape {t.shape}")
    if v.shape[0] != t.shape[0]:
        raise ValueError(f"values have {v.shape[0]} rows but t_s has {t.shape[0]} samples")
    if not np.all(np.isfinite(t)) or not np.all(np.isfinite(v)):
        raise ValueError("t_s and the pressure samples must be finite (no NaN or inf)")
    dt = np.diff(t)
    if np.any(dt <= 0):
        raise ValueError("t_s must be strictly increasing")
    step = 1.0 / sample_rate_hz
    median = float(np.median(dt))
    if abs(median - step) > _RATE_TOLERANCE * step:
        raise ValueError(
            f"sample_rate_hz {sample_rate_hz:g} Hz disagrees with the timestamps "
            f"(median step {median * 1e3:.4g} ms, expected {step * 1e3:.4g} ms)"
        )
    if float(dt.max()) > _MAX_GAP_SAMPLES * step:
        raise ValueError(
            f"t_s has a gap of {dt.max() * 1e3:.4g} ms (> {_MAX_GAP_SAMPLES} samples): "
            "too long to bridge"
        )
    n = int(np.floor((t[-1] - t[0]) / step + 1e-9)) + 1
    grid = t[0] + step * np.arange(n)
    if n == t.shape[0] and np.allclose(grid, t, rtol=0, atol=1e-9 * max(1.0, abs(t[-1]))):
        return grid, v.copy()
    flat = v.reshape(v.shape[0], -1)
    out = np.stack([np.interp(grid, t, flat[:, j]) for j in range(flat.shape[1])], axis=1)
    return grid, out.reshape((n, *v.shape[1:]))


def resample_to_rate(
    t_s: NDArray[np.float64],
    values: NDArray[np.float64],
    sample_rate_hz: float,
    target_hz: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Anti-aliased resampling of (n, k) samples onto ``t0 + j / target_hz``.

    A polyphase FIR (scipy's ``resample_poly``) removes content above the new Nyquist
    frequency before decimating; the ends are padded along a line so a signal sitting at
    ~100 kPa does not ring at the edges.
    """
    grid, uniform = to_uniform_grid(t_s, values, sample_rate_hz)
    up, down = rate_ratio(sample_rate_hz, target_hz)
    if up == down:
        return grid, uniform
    from scipy.signal import resample_poly  # 0.5-1.4 s to import: only a resampling needs it

    out = resample_poly(uniform, up, down, axis=0, padtype="line")
    t_out = grid[0] + np.arange(out.shape[0]) / target_hz
    keep = t_out <= grid[-1] + 1e-12  # resample_poly may emit one sample past the data
    return t_out[keep], np.ascontiguousarray(out[keep])


def interpolate_labels(
    t_label_s: NDArray[np.float64],
    labels: NDArray[np.float64],
    valid: NDArray[np.bool_],
    t_target_s: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Cubic-spline labels onto target times; a target is usable only between valid frames.

    Cubic rather than linear: a 4 Hz swing sampled at 60 fps loses ~2% of its amplitude
    under linear interpolation, which would bias the estimator's targets. Targets that fall
    inside a run of invalid frames, or in a run of fewer than 4 valid ones, are unusable.
    """
    t_all = np.asarray(t_label_s, dtype=np.float64)
    y_all = np.asarray(labels, dtype=np.float64)
    tt = np.asarray(t_target_s, dtype=np.float64)
    t = t_all[valid]
    if t.shape[0] < 4:
        raise ValueError(f"need at least 4 valid label frames, got {t.shape[0]}")
    nominal = float(np.median(np.diff(t_all)))
    y = y_all[valid]
    # One spline per run of consecutive valid frames: a spline across a gap would invent
    # the missing motion and spoil its neighbours too.
    breaks = np.flatnonzero(np.diff(t) > 1.5 * nominal) + 1
    out = np.zeros((tt.shape[0], *y.shape[1:]))
    usable = np.zeros(tt.shape[0], dtype=bool)
    for seg in np.split(np.arange(t.shape[0]), breaks):
        if seg.shape[0] < 4:
            continue
        ts = t[seg]
        inside = (tt >= ts[0]) & (tt <= ts[-1])
        out[inside] = CubicSpline(ts, y[seg], axis=0)(tt[inside])
        usable |= inside
    return out, usable
