"""Identify the twin's parameters from a rig's recordings (``tentacle twin fit``).

Each recording is replayed on a candidate twin: the same commanded angle, sample for sample
(``Twin.simulate``), and the twin's noise-free sensors (``sensors.pressure_kpa`` with the
noise, drift and out-of-plane terms off). The misfit is the stacked, weighted difference of
three streams the rig records on every trial, decimated to ``FIT_RATE_HZ``:

- the servo's measured angle minus the simulated one, over ``ANGLE_SCALE_RAD``;
- the tared load-cell thrust minus the simulated thrust, over ``THRUST_SCALE_N``;
- each pressure channel minus its own mean, against the simulated channel minus its mean,
  over ``PRESSURE_SCALE_KPA`` (the means carry the voids' sealed-in offsets and drift,
  which the fit leaves alone).

``scipy.optimize.least_squares`` minimises it over ``FIT_PARAMETERS`` in log space (each a
factor on the base preset's value, bounded to ``BOUND_FACTOR``), with a bounded number of
evaluations (``max_nfev``: the finite-difference Jacobian's are not counted in it). The
covariance is ``(J^T J)^-1 s^2`` at the optimum (J the Jacobian in log space, s^2 the
residuals' variance), so a parameter's sd is its relative uncertainty. A
parameter is unidentifiable where that relative sd exceeds ``MAX_RELATIVE_SD`` or its
Jacobian column is near-collinear with the others (variance inflation above ``MAX_VIF``);
such parameters are then held at the base preset's value and the rest refitted.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import scipy.optimize
from numpy.typing import NDArray

from drivers.recording import Recording
from drivers.sim import sensors
from drivers.sim.presets import TwinParams

# Stiffness (f0 in air, from which the modulus is solved), drag, servo lag (1/gain), the
# material damping and the pressure sensors' gain.
FIT_PARAMETERS: tuple[str, ...] = (
    "f0_hz",
    "drag_coefficient",
    "servo_gain_per_s",
    "damping_ratio",
    "pressure_gain_kpa",
)
FIT_RATE_HZ = 100.0
ANGLE_SCALE_RAD = 0.005
THRUST_SCALE_N = 0.02  # the load cell's noise
PRESSURE_SCALE_KPA = 0.05  # noise plus the out-of-plane bending the planar twin lacks
BOUND_FACTOR = 2.0
MAX_RELATIVE_SD = 0.1
MAX_VIF = 100.0
MAX_EVALUATIONS = 40
_QUIET: dict[str, Any] = {
    "pressure_noise_kpa": 0.0,
    "pressure_drift_kpa": 0.0,
    "out_of_plane_fraction": 0.0,
    "out_of_plane_curvature_per_m": 0.0,
}


@dataclass(frozen=True)
class FitResult:
    """The fitted twin and what the data say about it."""

    params: TwinParams  # the base preset with the fitted values
    fitted: dict[str, float]  # every fit parameter's value (held ones: the base's)
    relative_sd: dict[str, float]  # 1-sigma relative uncertainty (from the first fit)
    unidentifiable: tuple[str, ...]
    correlation: dict[str, dict[str, float]]
    rms: dict[str, float]  # per stream, in its own unit, at the final fit
    rms_start: dict[str, float]  # per stream at the base preset
    evaluations: int
    recordings: int

    def uncertainty(self) -> dict[str, float]:
        """1-sigma in each parameter's own unit, for the identifiable ones."""
        return {
            name: self.fitted[name] * self.relative_sd[name]
            for name in self.fitted
            if name not in self.unidentifiable
        }


def _streams(
    params: TwinParams, rec: Recording
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Simulated servo angle (n,), thrust (n,) and noise-free pressure (n, 3) of ``rec``."""
    from drivers.sim.twin import Twin

    twin = Twin(replace(params, **_QUIET))
    fs = rec.sample_rate_hz
    servo, phi, _dphi, thrust = twin.simulate(rec.commanded_angle_rad, fs)
    theta = np.diff(np.concatenate([servo[:, None], phi], axis=1), axis=1)
    p = sensors.pressure_kpa(
        theta, float(twin.chain.lengths[0]), fs, twin.params, np.zeros(3), np.random.default_rng(0)
    )
    return servo, thrust, p


def _residuals(params: TwinParams, recs: Sequence[Recording]) -> dict[str, NDArray[np.float64]]:
    """Weighted residuals per stream, every recording's decimated samples stacked."""
    out: dict[str, list[NDArray[np.float64]]] = {"angle": [], "thrust": [], "pressure": []}
    for rec in recs:
        step = max(1, round(rec.sample_rate_hz / FIT_RATE_HZ))
        servo, thrust, p = _streams(params, rec)
        pick = slice(0, None, step)
        out["angle"].append((rec.measured_angle_rad[pick] - servo[pick]) / ANGLE_SCALE_RAD)
        out["thrust"].append((rec.thrust_n[pick] - thrust[pick]) / THRUST_SCALE_N)
        meas = rec.pressure_kpa[pick] - rec.pressure_kpa[pick].mean(axis=0)
        sim = p[pick] - p[pick].mean(axis=0)
        out["pressure"].append(((meas - sim) / PRESSURE_SCALE_KPA).ravel())
    return {key: np.concatenate(parts) for key, parts in out.items()}


_SCALES = {"angle": ANGLE_SCALE_RAD, "thrust": THRUST_SCALE_N, "pressure": PRESSURE_SCALE_KPA}


def _rms(res: dict[str, NDArray[np.float64]]) -> dict[str, float]:
    return {k: float(np.sqrt(np.mean(v**2)) * _SCALES[k]) for k, v in res.items()}


class _Problem:
    """The misfit as a function of log factors on the free parameters."""

    def __init__(self, base: TwinParams, recs: Sequence[Recording], free: Sequence[str]) -> None:
        self.base, self.recs, self.free = base, recs, tuple(free)
        self.evaluations = 0

    def params(self, x: NDArray[np.float64]) -> TwinParams:
        values = {
            n: getattr(self.base, n) * math.exp(float(v)) for n, v in zip(self.free, x, strict=True)
        }
        return replace(self.base, **values)

    def __call__(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        self.evaluations += 1
        return np.concatenate(list(_residuals(self.params(x), self.recs).values()))

    def solve(self, x0: NDArray[np.float64], max_evaluations: int) -> scipy.optimize.OptimizeResult:
        bound = math.log(BOUND_FACTOR)
        return scipy.optimize.least_squares(
            self,
            x0,
            bounds=(-bound, bound),
            diff_step=1e-3,
            x_scale=0.1,
            max_nfev=max_evaluations,
        )


def _uncertainty(
    jac: NDArray[np.float64], resid: NDArray[np.float64], free: Sequence[str]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """(sd in log space, correlation matrix, variance inflation) from the Jacobian."""
    m, p = jac.shape
    s2 = float(resid @ resid) / max(1, m - p)
    cov = np.linalg.pinv(jac.T @ jac) * s2
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sd, sd)
    norms = np.linalg.norm(jac, axis=0)
    if p == 1:
        vif = np.ones(1)
    else:
        cols = jac / np.where(norms > 0, norms, 1.0)
        vif = np.diag(np.linalg.pinv(cols.T @ cols))
    vif = np.where(norms > 0, vif, np.inf)
    return sd, np.nan_to_num(corr), vif


def fit_twin(
    base: TwinParams,
    recordings: Sequence[Recording],
    *,
    parameters: Sequence[str] = FIT_PARAMETERS,
    max_evaluations: int = MAX_EVALUATIONS,
) -> FitResult:
    """Fit ``parameters`` of ``base`` to ``recordings`` (module docstring: the method)."""
    if not recordings:
        raise ValueError("twin fit needs at least one recording")
    for name in parameters:
        if name not in FIT_PARAMETERS:
            raise ValueError(f"cannot fit {name!r} (fit parameters: {', '.join(FIT_PARAMETERS)})")
        if not getattr(base, name) > 0:
            raise ValueError(f"the base preset's {name} must be > 0 to fit it in log space")
    problem = _Problem(base, recordings, parameters)
    rms_start = _rms(_residuals(base, recordings))
    first = problem.solve(np.zeros(len(parameters)), max_evaluations)
    sd, corr, vif = _uncertainty(first.jac, first.fun, parameters)
    weak = tuple(
        n
        for n, s, v in zip(parameters, sd, vif, strict=True)
        if not (s <= MAX_RELATIVE_SD and v <= MAX_VIF)
    )
    x = dict(zip(parameters, first.x, strict=True))
    if weak and len(weak) < len(parameters):
        keep = [n for n in parameters if n not in weak]
        again = _Problem(base, recordings, keep)
        second = again.solve(np.array([x[n] for n in keep]), max_evaluations)
        problem.evaluations += again.evaluations
        x = {n: 0.0 for n in weak} | dict(zip(keep, second.x, strict=True))
        sd_keep = _uncertainty(second.jac, second.fun, keep)[0]
        sd = np.array(
            [
                dict(zip(keep, sd_keep, strict=True)).get(n, s)
                for n, s in zip(parameters, sd, strict=True)
            ]
        )
    final = replace(base, **{n: getattr(base, n) * math.exp(float(x[n])) for n in parameters})
    return FitResult(
        params=final,
        fitted={n: float(getattr(final, n)) for n in parameters},
        relative_sd={n: float(s) for n, s in zip(parameters, sd, strict=True)},
        unidentifiable=weak,
        correlation={
            a: {b: float(corr[i, j]) for j, b in enumerate(parameters)}
            for i, a in enumerate(parameters)
        },
        rms=_rms(_residuals(final, recordings)),
        rms_start=rms_start,
        evaluations=problem.evaluations,
        recordings=len(recordings),
    )
