"""Swimming metrics from the shape over time: TWI, tip deflection, thrust, cycle selection.

Every metric is taken over whole steady-state cycles of the pitching wave, chosen from
device timestamps and the wave's phase (the wave starts at t = 0, ``drivers.waveform``).
The functions take plain arrays (a displacement field, a tip trace, a thrust trace) so the
estimator's shape and the twin's full body centerline are scored by the same code;
``score_trial`` is the one call the campaign loop makes. See docs/shape-and-metrics.md.

Imports numpy and scipy.signal only (never torch).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from estimators.fields import metric_field
from estimators.shape import as_finite, check_length, lateral_displacement, tip_range
from estimators.types import (
    METRIC_FIELDS,
    MetricField,
    MetricFrame,
    Scores,
    ShapeSeries,
    ShapeSource,
)

# The project's one metric definition. The paper does not say in which frame, from which
# shape or of which field (the centerline's x or its tangent angle) its TWI and tip range
# were taken; the twin's calibration study (docs/twin-calibration.md) settled it, metric by
# metric:
# - TWI of the tangent angle alpha(s, t), in the lab frame: the field the paper's
#   affine-curvature reconstruction works in, and the only candidate whose peak sits near the
#   paper's f/f0 = 0.4 and barely moves with amplitude (the lab-frame displacement peaks at
#   0.9-1.1 f0, the root-frame fields rise monotonically, the curvature peaks above 1 f0);
# - tip deflection in the root frame: only there does it grow with f and A and plateau past
#   the first mode in water, as the paper's Fig. 5b (in the lab frame it falls with f);
# - both from the affine reconstruction, as the paper's final results are.
DEFAULT_FIELD: MetricField = "angle"  # the field the TWI decomposes (estimators.fields)
DEFAULT_FRAME: MetricFrame = "lab"  # the TWI's frame
DEFAULT_TIP_FRAME: MetricFrame = "root"  # the tip deflection's (and tip range's) frame
DEFAULT_SHAPE_SOURCE: ShapeSource = "affine"


# --------------------------------------------------------------------------------------
# the traveling wave index (complex orthogonal decomposition, Feeny 2008)


@dataclass(frozen=True)
class ComplexModes:
    """The first complex orthogonal mode of a displacement field, for TWI and for plots.

    ``mode`` (n_points,) is the unit-norm first mode, turned in phase so that its real part
    is the major axis: ``mode = a*u1 + 1j*b*u2`` with unit real vectors ``u1 ⟂ u2`` and
    ``a >= b >= 0``. The mode splits into a standing part ``(a - b)*u1`` (``standing``) and
    a traveling part ``b*(u1 + 1j*u2)`` whose two real quadrature shapes ``b*u1``, ``b*u2``
    are the rows of ``traveling``. ``modal_coordinate`` (n_samples,) is the mode's complex
    amplitude over time: the first-mode field is ``Re(outer(modal_coordinate, mode))``.
    ``eigenvalues`` are the complex covariance's, descending (mode energies);
    ``energy_fraction`` is the first mode's share. ``twi = b / a = 1 / cond([Re v, Im v])``.
    """

    mode: NDArray[np.complex128]
    modal_coordinate: NDArray[np.complex128]
    eigenvalues: NDArray[np.float64]
    energy_fraction: float
    standing: NDArray[np.float64]
    traveling: NDArray[np.float64]
    twi: float


def _check_field(displacement: ArrayLike) -> NDArray[np.float64]:
    field = as_finite("displacement", displacement)
    if field.ndim != 2:
        raise ValueError(f"displacement must be 2-D (n_samples, n_points), got shape {field.shape}")
    n_samples, n_points = field.shape
    if n_points < 2:
        raise ValueError(f"displacement needs at least two points along the body, got {n_points}")
    if n_samples < 4:
        raise ValueError(f"displacement needs at least four samples in time, got {n_samples}")
    return field


def _first_mode(
    field: NDArray[np.float64],
) -> tuple[NDArray[np.complex128], NDArray[np.complex128], NDArray[np.float64]]:
    """Analytic signal, first eigenvector of its complex covariance, and all eigenvalues."""
    centred = field - field.mean(axis=0)
    scale = float(np.max(np.abs(centred)))
    if scale == 0.0 or scale <= 1e-12 * float(np.max(np.abs(field))):
        raise ValueError("displacement does not vary in time: no wave to decompose")
    # Scale to order one first so the covariance neither under- nor overflows.
    # scipy.signal costs 1.4 s to import: only a scored trial needs it, not every command
    # whose import graph reaches the metrics (check, results list).
    from scipy.signal import hilbert

    z = hilbert(centred / scale, axis=0)  # analytic signal along time
    cov = (z.T @ z.conj()) / z.shape[0]  # Hermitian; z(t) ~ c(t) * v  =>  cov ~ v v^H
    eigvals, eigvecs = np.linalg.eigh(cov)
    return z, eigvecs[:, -1], np.clip(eigvals[::-1], 0.0, None) * scale * scale


def _twi_of_mode(v: NDArray[np.complex128]) -> float:
    sv = np.linalg.svd(np.stack((v.real, v.imag), axis=1), compute_uv=False)
    return float(sv[1] / sv[0])  # 1 / cond; sv[0] > 0 because |v| = 1


def traveling_wave_index(displacement: ArrayLike) -> float:
    """TWI in [0, 1] of a real displacement field ``(n_samples, n_points)``.

    Time along axis 0 (whole cycles, so the FFT-based analytic signal has no edge effect),
    position along the body on axis 1, in whichever frame the caller chose. Complex
    orthogonal decomposition: remove each point's mean, analytic signal in time, complex
    covariance, first complex mode ``v``; ``TWI = 1 / cond([Re v, Im v])``: 1 for a pure
    traveling wave, 0 for a pure standing wave.
    """
    _, v, _ = _first_mode(_check_field(displacement))
    return _twi_of_mode(v)


def complex_modes(displacement: ArrayLike) -> ComplexModes:
    """The first complex mode of ``displacement`` and its standing/traveling split."""
    field = _check_field(displacement)
    z, v, eigvals = _first_mode(field)
    # Turn the phase so Re and Im are the ellipse's principal axes: sum(v'^2) real >= 0.
    v = v * np.exp(-0.5j * np.angle(np.sum(v * v)))
    a, b = float(np.linalg.norm(v.real)), float(np.linalg.norm(v.imag))
    u1 = v.real / a
    u2 = v.imag / b if b > 0 else np.zeros_like(u1)
    scale = float(np.max(np.abs(field - field.mean(axis=0))))
    total = float(eigvals.sum())
    return ComplexModes(
        mode=v,
        modal_coordinate=(z @ v.conj()) * scale,
        eigenvalues=eigvals,
        energy_fraction=float(eigvals[0] / total) if total > 0 else 0.0,
        standing=(a - b) * u1,
        traveling=np.stack((b * u1, b * u2)),
        twi=b / a,
    )


# --------------------------------------------------------------------------------------
# tip and thrust


def tip_deflection(tip_x: ArrayLike, length: float) -> float:
    """``atan(range(tip_x) / (2*length))`` in rad, over the samples given (whole cycles)."""
    x = as_finite("tip_x", tip_x, ndim=1)
    if x.size < 2:
        raise ValueError(f"tip_x needs at least two samples, got {x.size}")
    return math.atan(float(np.ptp(x)) / (2.0 * check_length(length)))


def cycle_average(
    t_s: ArrayLike, values: ArrayLike, frequency_hz: float, window: CycleWindow
) -> NDArray[np.float64]:
    """The average cycle of ``values`` (time on axis 0) over the window's whole cycles.

    Each cycle is read at the same phases (a cubic spline through the samples, at least 256
    phases per cycle and twice the samples' density) and the cycles are averaged, phase by
    phase: what repeats every cycle stays, what does not (sensor noise, offset drift
    propagated through an estimator) averages out. Returns ``(n_phases, ...)``.
    """
    from scipy.interpolate import CubicSpline

    t = _check_times("t_s", t_s)
    v = as_finite("values", values)
    if v.shape[0] != t.size:
        raise ValueError(f"values must have len(t_s)={t.size} rows, got shape {v.shape}")
    if not (math.isfinite(frequency_hz) and frequency_hz > 0):
        raise ValueError(f"frequency_hz must be a finite frequency > 0 Hz, got {frequency_hz!r}")
    period = 1.0 / frequency_hz
    per_cycle = period / float(np.median(np.diff(t)))
    n_phases = int(min(4000, max(256, math.ceil(2 * per_cycle))))
    phases = np.arange(n_phases) / n_phases
    times = window.start_s + period * (np.arange(window.n_cycles)[:, None] + phases[None, :])
    spline = CubicSpline(t, v, axis=0)
    return spline(times.ravel()).reshape(window.n_cycles, n_phases, *v.shape[1:]).mean(axis=0)


def thrust_stats(thrust_n: ArrayLike) -> tuple[float, float]:
    """Mean and sample standard deviation (ddof=1) of the load cell's thrust, in N."""
    f = as_finite("thrust_n", thrust_n, ndim=1)
    if f.size < 2:
        raise ValueError(f"thrust_n needs at least two samples, got {f.size}")
    return float(f.mean()), float(f.std(ddof=1))


# --------------------------------------------------------------------------------------
# cycle selection


@dataclass(frozen=True)
class CycleWindow:
    """Whole steady-state cycles ``[start_s, stop_s)`` on the device clock."""

    start_s: float
    stop_s: float
    n_cycles: int

    def mask(self, t_s: ArrayLike) -> NDArray[np.bool_]:
        """Samples of ``t_s`` inside the window (half-open: the stop belongs to the next cycle)."""
        t = np.asarray(t_s, dtype=np.float64)
        eps = 1e-9 * (self.stop_s - self.start_s) / max(self.n_cycles, 1)
        return (t >= self.start_s - eps) & (t < self.stop_s - eps)


def _check_times(name: str, t_s: ArrayLike) -> NDArray[np.float64]:
    t = as_finite(name, t_s, ndim=1)
    if t.size < 2:
        raise ValueError(f"{name} needs at least two samples, got {t.size}")
    if np.any(np.diff(t) <= 0):
        raise ValueError(f"{name} must be strictly increasing (device timestamps)")
    return t


def _whole_cycles(t: NDArray[np.float64], period: float, start: float) -> tuple[int, int]:
    """First whole cycle index covered by ``t`` from ``start`` on, and how many follow.

    A cycle [a, a+T) is covered when the record's first sample lies less than one sampling
    interval after a and its last sample at most one sampling interval before a+T (each
    sample stands for the interval after it; dt is the median spacing).
    """
    dt = float(np.median(np.diff(t)))
    tol = 1e-6 * dt
    first = max(0, math.ceil((t[0] - dt - start + tol) / period))
    last = math.floor((t[-1] + dt - start + tol) / period)  # cycles [first, last) are whole
    return first, last - first


def cycle_window(
    t_s: ArrayLike,
    frequency_hz: float,
    warmup_cycles: int,
    measured_cycles: int | None = None,
    phase0_s: float = 0.0,
) -> CycleWindow:
    """The whole steady-state cycles that ``t_s`` covers: after ``warmup_cycles``, at most
    ``measured_cycles`` (all there are when None). The wave's phase 0 is at ``phase0_s``.

    ValueError if not one whole cycle remains.
    """
    t = _check_times("t_s", t_s)
    if not (math.isfinite(frequency_hz) and frequency_hz > 0):
        raise ValueError(f"frequency_hz must be a finite frequency > 0 Hz, got {frequency_hz!r}")
    if int(warmup_cycles) != warmup_cycles or warmup_cycles < 0:
        raise ValueError(f"warmup_cycles must be an integer >= 0, got {warmup_cycles!r}")
    if measured_cycles is not None and (
        int(measured_cycles) != measured_cycles or measured_cycles < 1
    ):
        raise ValueError(
            f"measured_cycles must be an integer >= 1 or None, got {measured_cycles!r}"
        )
    if not math.isfinite(phase0_s):
        raise ValueError(f"phase0_s must be finite, got {phase0_s!r}")
    period = 1.0 / frequency_hz
    start = phase0_s + warmup_cycles * period
    first, n = _whole_cycles(t, period, start)
    if measured_cycles is not None:
        n = min(n, int(measured_cycles))
    if n < 1:
        raise ValueError(
            f"t_s ({t[0]:.4g} s to {t[-1]:.4g} s) holds no whole steady-state cycle of "
            f"{frequency_hz:g} Hz after {warmup_cycles} warm-up cycle(s)"
        )
    a = start + first * period
    return CycleWindow(start_s=a, stop_s=a + n * period, n_cycles=n)


def select_cycles(
    t_s: ArrayLike,
    frequency_hz: float,
    warmup_cycles: int,
    measured_cycles: int | None = None,
    phase0_s: float = 0.0,
) -> NDArray[np.bool_]:
    """Boolean mask of the samples of ``t_s`` in whole steady-state cycles (see cycle_window)."""
    return cycle_window(t_s, frequency_hz, warmup_cycles, measured_cycles, phase0_s).mask(t_s)


# --------------------------------------------------------------------------------------
# scoring a trial


def score_displacement(
    t_s: ArrayLike,
    displacement: ArrayLike,
    length_m: float,
    thrust_t_s: ArrayLike,
    thrust_n: ArrayLike,
    frequency_hz: float,
    warmup_cycles: int,
    measured_cycles: int | None = None,
    *,
    frame: MetricFrame,
    shape_source: ShapeSource,
    tip_x: ArrayLike | None = None,
    tip_frame: MetricFrame | None = None,
    phase0_s: float = 0.0,
    field: MetricField = "displacement",
) -> Scores:
    """Scores from a field ``(len(t_s), n_points)`` of the body and the thrust trace.

    The general entry: the twin passes its full body field (``shape_source="body"``),
    ``score_trial`` the estimator's. ``field`` names what ``displacement`` holds (the
    centerline's x, its tangent angle or its curvature: ``estimators.fields``); the TWI is
    taken on it. ``tip_x`` defaults to the field's last column when the field is the
    displacement (the last point along the body is the tip) and is required otherwise;
    ``tip_frame`` records the frame ``tip_x`` was taken in (default: the field's
    ``frame``). Shape and thrust have their own clocks; both are cut to the same whole
    cycles (as many as both cover).
    """
    t = _check_times("t_s", t_s)
    values = as_finite("displacement", displacement)
    if values.ndim != 2 or values.shape[0] != t.size:
        raise ValueError(
            f"displacement must be (len(t_s)={t.size}, n_points), got shape {values.shape}"
        )
    if field not in METRIC_FIELDS:
        raise ValueError(f"field must be one of {', '.join(METRIC_FIELDS)}, got {field!r}")
    if tip_x is None and field != "displacement":
        raise ValueError(f"tip_x is needed when the field is {field!r}, not the displacement")
    tip = values[:, -1] if tip_x is None else as_finite("tip_x", tip_x, ndim=1)
    if tip.shape != t.shape:
        raise ValueError(f"tip_x must be (len(t_s)={t.size},), got shape {tip.shape}")
    tt = _check_times("thrust_t_s", thrust_t_s)
    thrust = as_finite("thrust_n", thrust_n, ndim=1)
    if thrust.shape != tt.shape:
        raise ValueError(f"thrust_n must be (len(thrust_t_s)={tt.size},), got {thrust.shape}")
    if frame not in ("root", "lab"):
        raise ValueError(f"frame must be 'root' or 'lab', got {frame!r}")
    tip_frame = frame if tip_frame is None else tip_frame
    if tip_frame not in ("root", "lab"):
        raise ValueError(f"tip_frame must be 'root' or 'lab', got {tip_frame!r}")
    length = check_length(length_m, "length_m")
    w_shape = cycle_window(t, frequency_hz, warmup_cycles, measured_cycles, phase0_s)
    w_thrust = cycle_window(tt, frequency_hz, warmup_cycles, measured_cycles, phase0_s)
    # One window both clocks cover whole: the later start, the fewer cycles.
    start = max(w_shape.start_s, w_thrust.start_s)
    stop = min(w_shape.stop_s, w_thrust.stop_s)
    n = round((stop - start) * frequency_hz)
    if n < 1:
        raise ValueError("shape and thrust clocks share no whole steady-state cycle")
    window = CycleWindow(start_s=start, stop_s=start + n / frequency_hz, n_cycles=n)
    m_shape, m_thrust = window.mask(t), window.mask(tt)
    mean, std = thrust_stats(thrust[m_thrust])
    # The tip's range is taken on the average cycle: the range of the raw samples is an
    # extreme value that noise only ever widens, and more the more cycles are measured
    # (docs/shape-and-metrics.md, "Tip deflection on the average cycle").
    tip_cycle = cycle_average(t, tip, frequency_hz, window)
    return Scores(
        twi=traveling_wave_index(values[m_shape]),
        tip_deflection_rad=tip_deflection(tip_cycle, length),
        tip_range_m=tip_range(tip_cycle),
        thrust_mean_n=mean,
        thrust_std_n=std,
        n_cycles=n,
        frame=frame,
        shape_source=shape_source,
        tip_frame=tip_frame,
        field=field,
    )


def score_trial(
    shape: ShapeSeries,
    thrust_t_s: ArrayLike,
    thrust_n: ArrayLike,
    frequency_hz: float,
    warmup_cycles: int,
    measured_cycles: int | None,
    frame: MetricFrame = DEFAULT_FRAME,
    n_points: int = 50,
    phase0_s: float = 0.0,
    tip_frame: MetricFrame = DEFAULT_TIP_FRAME,
    field: MetricField = DEFAULT_FIELD,
) -> Scores:
    """Score one trial from the estimator's shape and the load cell (the campaign's call).

    The TWI is taken on ``field`` of the shape (``estimators.fields``: the body's x, its
    tangent angle or its curvature) at ``n_points`` equally spaced arc lengths in ``frame``
    ("root": relative to the pitching root; "lab": rotated by the servo angle), the tip's x
    in ``tip_frame``; TWI, tip deflection and thrust are taken over the same whole
    steady-state cycles.
    """
    if not isinstance(shape, ShapeSeries):
        raise ValueError(f"shape must be an estimators.types.ShapeSeries, got {type(shape)!r}")
    values = metric_field(
        shape.coords, shape.length_m, shape.model, field, n_points, frame, shape.base_angle_rad
    )
    tip_x = (
        values[:, -1]
        if tip_frame == frame and field == "displacement"
        else lateral_displacement(
            shape.coords, shape.length_m, shape.model, 2, tip_frame, shape.base_angle_rad
        )[:, -1]
    )
    return score_displacement(
        shape.t_s,
        values,
        shape.length_m,
        thrust_t_s,
        thrust_n,
        frequency_hz,
        warmup_cycles,
        measured_cycles,
        frame=frame,
        shape_source=shape.model,
        tip_x=tip_x,
        tip_frame=tip_frame,
        phase0_s=phase0_s,
        field=field,
    )
