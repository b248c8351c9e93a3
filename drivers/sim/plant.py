"""The twin stepped one millisecond at a time from a servo goal: the co-simulation's plant.

``drivers.sim.twin.Twin`` plays a whole trial from a known commanded wave. Against the
compiled firmware the wave is not known in advance: the firmware makes it, and the plant
only sees the servo pulses it produces. :class:`SteppedPlant` therefore advances the same
models causally, one tick of ``TICK_S``: the servo (``servo_track``, continuing its
motion), the tentacle (``physics.integrate``), the sensors (the same transfer functions as
``drivers.sim.sensors``, with each filter's and noise process's state carried from tick to
tick), and returns what the board's pins see at the tick's start: the potentiometer's and
the pressure sensors' voltages and the load cell's counts. The noise streams are the
plant's own (seeded from the twin's seed), so numbers differ from ``sim://`` draw for draw
but not in distribution.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from drivers.sim import physics
from drivers.sim.sensors import OUT_OF_PLANE_TIME_S, VOID_ANGLES_RAD, VOID_DEPTHS_M
from drivers.sim.servo import _servo_kernel
from drivers.sim.twin import Twin

TICK_S = 1e-3
SUPPLY_V = 5.0  # MPXH6115A supply and the ADC's reference (AVcc)
ADC_FULL_SCALE = 1023  # the ATmega328P's 10-bit converter
# The servo potentiometer as wired in docs/firmware.md: 0.5 V at -90 deg, 4.5 V at +90 deg.
POT_V_AT_MINUS90 = 0.5
POT_V_PER_RAD = 4.0 / math.pi


@dataclass(frozen=True)
class PinValues:
    """What the board's pins see at one tick: volts and the HX711's counts."""

    pot_v: float
    pressure_v: NDArray[np.float64]  # (3,)
    load_counts: int


def adc_volts(volts: float | NDArray[np.float64]) -> NDArray[np.float64]:
    """The voltage to feed a simulated ADC (which truncates) so that it rounds, as real ones
    do to within their offset error: half a count added."""
    return np.asarray(volts) + 0.5 * SUPPLY_V / ADC_FULL_SCALE


class SteppedPlant:
    """The servo, tentacle and sensors of ``twin``, advanced one tick per :meth:`step`."""

    def __init__(self, twin: Twin) -> None:
        self.twin = twin
        p = twin.params
        self.params = p
        self.kargs = physics.kernel_args(twin.chain)
        self.nsub = twin.substeps(1.0 / TICK_S)
        self.dt = TICK_S / self.nsub
        self.link0 = float(twin.chain.lengths[0])
        self.depth_frac = VOID_DEPTHS_M / self.link0
        self.cos_void, self.sin_void = np.cos(VOID_ANGLES_RAD), np.sin(VOID_ANGLES_RAD)
        n = twin.chain.n
        self.theta = 0.0  # servo angle
        self.rate = 0.0  # servo speed
        self.phi = np.zeros(n)
        self.dphi = np.zeros(n)
        self.rng = np.random.default_rng(np.random.SeedSequence(twin.seed, spawn_key=(2,)))
        rng = self.rng
        # Each slow process starts in its stationary distribution, as the twin's do.
        self.a_oop = math.exp(-TICK_S / OUT_OF_PLANE_TIME_S)
        self.gain = rng.standard_normal() * p.out_of_plane_fraction
        self.rest = rng.standard_normal() * p.out_of_plane_curvature_per_m
        tau, lag = p.pressure_drift_time_s, p.pressure_drift_smoothing_s
        self.a_drift = math.exp(-TICK_S / tau)
        self.drift = rng.standard_normal(3) * p.pressure_drift_kpa
        self.lagged = self.drift.copy()
        self.drift_r = 1.0
        if lag > 0 and p.pressure_drift_kpa > 0:
            self.drift_r = tau / (tau + lag)
            r = self.drift_r
            self.lagged = r * self.drift + rng.standard_normal(
                3
            ) * p.pressure_drift_kpa * math.sqrt(r * (1.0 - r))
            self.a_lag = math.exp(-TICK_S / lag)
        self.a_tube = math.exp(-TICK_S / p.tubing_time_constant_s)
        self.tube: NDArray[np.float64] | None = None
        self.p_rest = p.atmospheric_kpa + twin.seal_offsets_kpa
        self.boyle_gain = p.pressure_gain_kpa / p.atmospheric_kpa
        self.cpn = twin.calibration.load.counts_per_newton
        self.pressure_cal = twin.calibration.pressure

    def _ou(self, x: float | NDArray[np.float64], a: float, std: float, size: int | None = None):
        noise = self.rng.standard_normal(size) if size else self.rng.standard_normal()
        return a * x + noise * std * math.sqrt(1.0 - a * a)

    def _pressure_kpa(self) -> NDArray[np.float64]:
        p = self.params
        # sensors.root_curvature for one sample: the clamp joint and the next one.
        k0 = 2.0 * (self.phi[0] - self.theta) / self.link0
        k1 = (self.phi[1] - self.phi[0]) / self.link0
        k_in = k0 + (k1 - k0) * self.depth_frac
        k_out = self.gain * k_in[0] + self.rest
        strain = p.void_radius_m * (k_in * self.cos_void + k_out * self.sin_void)
        static = self.p_rest / (1.0 + self.boyle_gain * strain)
        a = self.a_tube
        self.tube = static if self.tube is None else a * self.tube + (1.0 - a) * static
        drift = self.lagged / math.sqrt(self.drift_r)
        return self.tube + drift + self.rng.standard_normal(3) * p.pressure_noise_kpa

    def _advance_noise(self) -> None:
        p = self.params
        self.gain = self._ou(self.gain, self.a_oop, p.out_of_plane_fraction)
        self.rest = self._ou(self.rest, self.a_oop, p.out_of_plane_curvature_per_m)
        self.drift = self._ou(self.drift, self.a_drift, p.pressure_drift_kpa, 3)
        if self.drift_r < 1.0:
            self.lagged = self.a_lag * self.lagged + (1.0 - self.a_lag) * self.drift
        else:
            self.lagged = self.drift

    def step(self, goal_rad: float) -> tuple[PinValues, float]:
        """The pins at this tick's start, then the tick played with ``goal_rad`` held.

        Returns the pins and the thrust (N) at the tick's start (the truth of the load).
        """
        p = self.params
        kpa = self._pressure_kpa()
        goal = np.full(self.nsub, float(goal_rad))
        # servo.servo_track's kernel, called directly: its checks cost more than the step.
        beta, dbeta = _servo_kernel(
            goal,
            self.theta,
            self.dt,
            p.servo_gain_per_s,
            p.servo_max_speed_rad_s,
            p.servo_max_accel_rad_s2,
            self.rate,
        )
        phi, dphi, thrust = physics.integrate(
            self.phi, self.dphi, beta, dbeta, self.nsub, self.dt, *self.kargs
        )
        pot_v = POT_V_AT_MINUS90 + (self.theta + math.pi / 2) * POT_V_PER_RAD
        pc = self.pressure_cal
        pressure_v = pc.supply_v * (pc.sensitivity_per_kpa * kpa + pc.offset_fraction)
        load = float(thrust[0]) + self.rng.standard_normal() * p.load_noise_n
        counts = round(self.twin.load_offset_counts + load * self.cpn)
        counts = max(-(1 << 23), min((1 << 23) - 1, counts))
        pins = PinValues(pot_v, pressure_v, counts)
        thrust0 = float(thrust[0])
        self.theta = float(beta[-1] + dbeta[-1] * self.dt)
        self.rate = float(dbeta[-1])
        self.phi, self.dphi = phi[-1].copy(), dphi[-1].copy()
        self._advance_noise()
        return pins, thrust0
