"""The twin's sensors, modelled as sensors: root voids -> tubing -> MPXH6115A -> ADC; load cell.

Pressure. Three sealed air voids sit in the root at different angles around the axis and
different depths along it. Bending the root strains each void by ``r * kappa . n_void``
(the in-plane curvature from the chain plus a small out-of-plane curvature the planar model
cannot produce: a slowly wandering fraction of the in-plane one, and a faint wobble at rest).
The sealed gas follows Boyle's law, the collar's
amplification is folded into one gain, the tubing low-passes the signal (first order), the
offsets drift slowly (an Ornstein-Uhlenbeck process over minutes), white noise is added and
the ADC quantises through ``drivers.calibration`` so the host's conversion is the exact
inverse of what the twin sends.

Load cell. The true axial fluid force plus white noise at the scale of the thrust itself,
in counts with an untared offset (tare measures it at rest).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy.signal import lfilter

from drivers.calibration import RigCalibration
from drivers.sim.presets import TwinParams

# Angular position of each void around the axis (rad, from the pitching plane's +x side)
# and its depth along the root (m). Different depths let three channels tell q1 from q2.
VOID_ANGLES_RAD = np.deg2rad(np.array([10.0, 130.0, 250.0]))
VOID_DEPTHS_M = np.array([0.004, 0.009, 0.014])
OUT_OF_PLANE_TIME_S = 0.4  # correlation time of the out-of-plane wobble


def ou_process(
    rng: np.random.Generator, n: int, dt_s: float, std: float, tau_s: float, channels: int = 1
) -> NDArray[np.float64]:
    """Stationary Ornstein-Uhlenbeck samples (n, channels): exact discretisation (AR(1))."""
    if std == 0.0:
        return np.zeros((n, channels))
    a = math.exp(-dt_s / tau_s)
    innov = rng.standard_normal((n, channels)) * std * math.sqrt(1.0 - a * a)
    innov[0] = rng.standard_normal(channels) * std  # start in the stationary distribution
    return lfilter([1.0], [1.0, -a], innov, axis=0)


def root_curvature(
    joint_angles_rad: NDArray[np.float64], link_length_m: float, depths_m: NDArray[np.float64]
) -> NDArray[np.float64]:
    """In-plane curvature (1/m) at ``depths_m`` along the root, (n, len(depths)).

    For the Hencky chain the clamp joint's angle is kappa(0)*l/2 and interior joint j's is
    kappa(j*l)*l; the curvature between is interpolated linearly.
    """
    k0 = 2.0 * joint_angles_rad[:, 0] / link_length_m
    k1 = joint_angles_rad[:, 1] / link_length_m
    frac = depths_m / link_length_m
    return k0[:, None] + (k1 - k0)[:, None] * frac[None, :]


def pressure_kpa(
    joint_angles_rad: NDArray[np.float64],
    link_length_m: float,
    sample_rate_hz: float,
    params: TwinParams,
    seal_offsets_kpa: NDArray[np.float64],
    rng: np.random.Generator,
) -> NDArray[np.float64]:
    """Analogue pressure at each sensor (n, 3), kPa absolute, before the ADC."""
    n = joint_angles_rad.shape[0]
    dt = 1.0 / sample_rate_hz
    k_in = root_curvature(joint_angles_rad, link_length_m, VOID_DEPTHS_M)
    # Out of plane: side forces (vortex shedding, imperfect planarity) scale with the in-plane
    # motion, with a slowly wandering gain; plus a faint wobble of the tank's water at rest.
    gain = ou_process(rng, n, dt, params.out_of_plane_fraction, OUT_OF_PLANE_TIME_S)
    rest = ou_process(rng, n, dt, params.out_of_plane_curvature_per_m, OUT_OF_PLANE_TIME_S)
    k_out = gain * k_in[:, :1] + rest
    # Fibre strain at (r cos psi, r sin psi) of a section bent toward -x by kappa > 0: the +x
    # side is on the outside of the bend and stretches, so strain = +r kappa cos(psi).
    strain = params.void_radius_m * (
        k_in * np.cos(VOID_ANGLES_RAD)[None, :] + k_out * np.sin(VOID_ANGLES_RAD)[None, :]
    )
    p_rest = params.atmospheric_kpa + seal_offsets_kpa
    # Boyle: p V = const, V = V0 (1 + g*strain) with the collar's gain g.
    g = params.pressure_gain_kpa / params.atmospheric_kpa
    p = p_rest[None, :] / (1.0 + g * strain)
    # Tubing: first-order lag (exact for a held input), started in its steady state.
    a = math.exp(-dt / params.tubing_time_constant_s)
    zi = (a * p[0])[None, :]
    p, _ = lfilter([1.0 - a], [1.0, -a], p, axis=0, zi=zi)
    drift = offset_drift(rng, n, dt, params)
    noise = rng.standard_normal((n, 3)) * params.pressure_noise_kpa
    return p + drift + noise


def offset_drift(
    rng: np.random.Generator, n: int, dt_s: float, params: TwinParams
) -> NDArray[np.float64]:
    """The voids' slow offset drift (n, 3), kPa: an Ornstein-Uhlenbeck process over minutes
    (std ``pressure_drift_kpa``, time ``pressure_drift_time_s``), seen through a first-order
    thermal lag of ``pressure_drift_smoothing_s`` and rescaled to the same std.

    Why the lag: the drift's cause is the sealed gas's temperature (Gay-Lussac: 0.1 K moves
    101 kPa by 0.035 kPa), and the gas sits millimetres deep in silicone, which passes the
    tank's temperature on only over tens of seconds. A bare OU process is as rough as a
    Markov process can be (increments ~ sqrt(dt) at every scale); the lag makes it smooth
    below its time constant, as a thermal drift is. 0 keeps the bare OU process.
    """
    tau, lag = params.pressure_drift_time_s, params.pressure_drift_smoothing_s
    ou = ou_process(rng, n, dt_s, params.pressure_drift_kpa, tau, 3)
    if lag == 0.0 or params.pressure_drift_kpa == 0.0:
        return ou
    # Stationary start of the pair (ou, lagged): Var(lagged) = Cov(ou, lagged) = r * std^2
    # with r = tau / (tau + lag), so lagged(0) | ou(0) ~ N(r ou(0), r (1 - r) std^2). The
    # draw comes from a child stream so the other noises' draws do not move.
    r = tau / (tau + lag)
    start_rng = rng.spawn(1)[0]
    start = r * ou[0] + start_rng.standard_normal(3) * params.pressure_drift_kpa * math.sqrt(
        r * (1.0 - r)
    )
    a = math.exp(-dt_s / lag)
    lagged, _ = lfilter([1.0 - a], [1.0, -a], ou, axis=0, zi=(a * start)[None, :])
    return lagged / math.sqrt(r)


def sensor_counts(
    p_kpa: NDArray[np.float64],
    thrust_n: NDArray[np.float64],
    params: TwinParams,
    calibration: RigCalibration,
    load_offset_counts: float,
    rng: np.random.Generator,
) -> tuple[NDArray[np.int32], NDArray[np.int32]]:
    """What the microcontroller sends: pressure ADC counts (n, 3) and load counts (n,)."""
    pressure_counts = calibration.pressure.to_counts(p_kpa)
    load = thrust_n + rng.standard_normal(thrust_n.shape[0]) * params.load_noise_n
    load_counts = calibration.load.to_counts(load, load_offset_counts)
    return pressure_counts, load_counts
