"""The digital twin: a calibrated tapered tentacle pitched by a servo in a water tank.

``Twin(params, seed)`` couples the servo model (drivers.sim.servo), the chain mechanics
(drivers.sim.physics) and the sensors (drivers.sim.sensors). ``run_waveform`` plays a trial
and returns what the microcontroller would send (raw counts) beside the truth: the true
thrust, the true centerline fitted as a camera pipeline would (60 fps, affine q and cubic c
in the root frame) and the trial's true metrics under the project's metric definition.

Determinism: a run draws its randomness from ``SeedSequence(seed, spawn_key=(1, trial))``
and the twin's fixed quirks (seal offsets, load-cell zero) from ``spawn_key=(0,)``; the
mechanics are deterministic, so seed, setting and trial index fix every number bit for bit.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from drivers.calibration import RigCalibration
from drivers.recording import GroundTruth, Recording
from drivers.sim import physics, sensors
from drivers.sim.preset_file import preset_params
from drivers.sim.presets import AIR_DENSITY_KG_M3, PRESETS, TwinParams
from drivers.sim.servo import servo_track
from drivers.sim.twin_metrics import candidate_metrics, project_metrics
from drivers.waveform import Waveform

if TYPE_CHECKING:
    pass

__all__ = ["PRESETS", "Twin", "TwinParams", "TwinRun"]

CAMERA_FPS = 60.0
_RK4_STABILITY = 2.0  # |lambda| dt bound (RK4's stability limit is ~2.8 on both axes)


@dataclass(frozen=True)
class TwinRun:
    """One trial on the twin: the device's raw streams and the truth behind them."""

    t_s: NDArray[np.float64]  # (n,) device time from the wave's start
    commanded_angle_rad: NDArray[np.float64]  # (n,) the goal sent to the servo
    servo_angle_rad: NDArray[np.float64]  # (n,) the servo's actual angle (drives the chain)
    pressure_counts: NDArray[np.int32]  # (n, 3) raw ADC counts
    load_counts: NDArray[np.int32]  # (n,) raw load-cell counts, untared
    thrust_n: NDArray[np.float64]  # (n,) true axial fluid force (+ pushes toward the root)
    truth: GroundTruth
    sample_rate_hz: float
    waveform: Waveform | None = None
    pressure_kpa: NDArray[np.float64] | None = None  # (n, 3) analogue pressure before the ADC
    joint_angles_rad: NDArray[np.float64] | None = None  # (n, links) chain bending per joint


@functools.lru_cache(maxsize=32)
def _calibrated(params: TwinParams) -> tuple[float, physics.Chain, physics.Chain, float]:
    """Young's modulus that puts the first mode in air at f0, the chains in water and in air,
    and the largest stable RK4 step in the working fluid."""
    probe = _chain(params, 1.0, AIR_DENSITY_KG_M3)
    # Every frequency scales with sqrt(E): solve E from the first mode of a unit-modulus chain.
    w1 = math.sqrt(
        scipy.linalg.eigh(
            probe.linear_stiffness_matrix(),
            probe.linear_mass_matrix(),
            eigvals_only=True,
            subset_by_index=[0, 0],
        )[0]
    )
    modulus = (2.0 * math.pi * params.f0_hz / w1) ** 2
    water = _chain(params, modulus, params.fluid_density_kg_m3)
    air = _chain(params, modulus, AIR_DENSITY_KG_M3)
    return modulus, water, air, max_stable_step(water)


def _chain(params: TwinParams, modulus: float, fluid_density: float) -> physics.Chain:
    return physics.build_chain(
        n_links=params.n_links,
        length_m=params.length_m,
        root_diameter_m=params.root_diameter_m,
        tip_diameter_m=params.tip_diameter_m,
        density_kg_m3=params.density_kg_m3,
        youngs_modulus_pa=modulus,
        damping_ratio=params.damping_ratio,
        damping_model=params.damping_model,
        root_stiffness_factor=params.root_stiffness_factor,
        fluid_density_kg_m3=fluid_density,
        drag_coefficient=params.drag_coefficient,
        added_mass_coefficient=params.added_mass_coefficient,
        friction_coefficient=params.friction_coefficient,
    )


def max_stable_step(chain: physics.Chain) -> float:
    """Largest RK4 step for the linearised chain: |lambda_max| dt <= _RK4_STABILITY."""
    m = chain.linear_mass_matrix()
    k = chain.linear_stiffness_matrix()
    c = chain.linear_damping_matrix()
    n = chain.n
    minv = np.linalg.inv(m)
    a = np.block([[np.zeros((n, n)), np.eye(n)], [-minv @ k, -minv @ c]])
    lam = np.abs(np.linalg.eigvals(a)).max()
    return _RK4_STABILITY / float(lam)


class Twin:
    """A simulated tentacle rig. ``Twin.from_preset("dragonskin", seed=3)`` or ``Twin(params)``."""

    def __init__(
        self, params: TwinParams, seed: int = 0, calibration: RigCalibration | None = None
    ) -> None:
        if not isinstance(params, TwinParams):
            raise ValueError(f"params must be a TwinParams, got {type(params).__name__}")
        if int(seed) != seed or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        self.params = params
        self.seed = int(seed)
        self.calibration = calibration if calibration is not None else RigCalibration()
        rng = np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=(0,)))
        # The twin's own quirks, fixed for its life: the voids' sealed-in pressure offsets and
        # the load-cell amplifier's zero.
        self.seal_offsets_kpa = rng.normal(0.0, 0.8, 3)
        self.load_offset_counts = float(params.load_offset_counts + rng.normal(0.0, 2000.0))

    @classmethod
    def from_preset(cls, material: str, seed: int = 0, **overrides: Any) -> Twin:
        """A twin of a named preset (``PRESETS``) or of a preset file (``*.yaml``, written by
        ``tentacle twin fit``: drivers.sim.preset_file), with optional TwinParams overrides.

        The overrides are TwinParams fields of mixed types; ``dataclasses.replace`` refuses
        an unknown name.
        """
        base = preset_params(material)
        params = replace(base, **overrides) if overrides else base
        return cls(params, seed)

    # ------------------------------------------------------------------ mechanics

    @property
    def youngs_modulus_pa(self) -> float:
        """The effective modulus solved from f0 in air."""
        return _calibrated(self.params)[0]

    @property
    def chain(self) -> physics.Chain:
        """The discretised tentacle in its working fluid."""
        return _calibrated(self.params)[1]

    @property
    def chain_in_air(self) -> physics.Chain:
        return _calibrated(self.params)[2]

    def substeps(self, sample_rate_hz: float, chain: physics.Chain | None = None) -> int:
        """RK4 substeps per sample for a stable, accurate integration."""
        dt_max = _calibrated(self.params)[3] if chain is None else max_stable_step(chain)
        return max(1, math.ceil(1.0 / (sample_rate_hz * dt_max)))

    def simulate(
        self,
        commanded_rad: NDArray[np.float64],
        sample_rate_hz: float,
        *,
        chain: physics.Chain | None = None,
        phi0: NDArray[np.float64] | None = None,
        dphi0: NDArray[np.float64] | None = None,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Servo and chain for a commanded angle held per sample.

        Returns ``servo_angle (n,), phi (n, links), dphi (n, links), thrust (n,)`` at the
        sample instants (sample 0 is the initial state). ``chain`` overrides the fluid (e.g.
        ``chain_in_air``); ``phi0``/``dphi0`` set the initial state (default: straight at rest,
        aligned with the first command).
        """
        _check_rate(sample_rate_hz)
        cmd = np.ascontiguousarray(commanded_rad, dtype=np.float64)
        if cmd.ndim != 1 or cmd.size < 2:
            raise ValueError(f"commanded_rad must be 1-D with >= 2 samples, got {cmd.shape}")
        if not np.all(np.isfinite(cmd)):
            raise ValueError("commanded_rad holds NaN or infinite values")
        ch = self.chain if chain is None else chain
        beta, dbeta, nsub, dt = self.servo_motion(cmd, sample_rate_hz, chain)
        n = ch.n
        phi_start = np.full(n, float(cmd[0])) if phi0 is None else np.asarray(phi0, dtype=float)
        dphi_start = np.zeros(n) if dphi0 is None else np.asarray(dphi0, dtype=float)
        phi, dphi, thrust = physics.integrate(
            phi_start, dphi_start, beta, dbeta, nsub, dt, *physics.kernel_args(ch)
        )
        servo = np.append(beta[::nsub], beta[-1] + dbeta[-1] * dt)
        return servo, phi, dphi, thrust

    def servo_motion(
        self, commanded_rad: NDArray[np.float64], sample_rate_hz: float, chain: physics.Chain | None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], int, float]:
        """The servo's angle and rate at every RK4 substep for a command held per sample:
        ``(beta, dbeta, substeps per sample, substep dt)``."""
        nsub = self.substeps(sample_rate_hz, chain)
        dt = 1.0 / (sample_rate_hz * nsub)
        p = self.params
        # The firmware updates the goal once per sample; the servo runs at the substep rate.
        goal = np.repeat(commanded_rad[:-1], nsub)
        beta, dbeta = servo_track(
            goal,
            dt,
            gain_per_s=p.servo_gain_per_s,
            max_speed_rad_s=p.servo_max_speed_rad_s,
            max_accel_rad_s2=p.servo_max_accel_rad_s2,
            theta0_rad=float(commanded_rad[0]),
        )
        return beta, dbeta, nsub, dt

    # ------------------------------------------------------------------ trials

    def run_waveform(
        self, waveform: Waveform, sample_rate_hz: float = 1000.0, trial_index: int = 0
    ) -> TwinRun:
        """Play one trial of ``waveform``; samples at ``k / sample_rate_hz`` over its duration."""
        if not isinstance(waveform, Waveform):
            raise ValueError(f"waveform must be a drivers.waveform.Waveform, got {waveform!r}")
        _check_rate(sample_rate_hz)
        n = max(2, round(waveform.duration_s * sample_rate_hz))
        t = np.arange(n) / sample_rate_hz
        cmd = waveform.angle(t)
        return self.run_commanded(cmd, sample_rate_hz, trial_index, waveform=waveform)

    def recording_of(self, run: TwinRun) -> Recording:
        """``run`` as a perfect host would record it, without the serial path: pressures
        converted back from the ADC counts, the measured angle the servo's actual one, the
        thrust the true (noise-free, tared) thrust, the truth attached. Used where the wire
        is not the point (estimator checks); campaigns go through ``sim://`` instead."""
        if run.waveform is None:
            raise ValueError("recording_of needs a run played from a Waveform (run_waveform)")
        return Recording(
            t_s=run.t_s,
            commanded_angle_rad=run.commanded_angle_rad,
            measured_angle_rad=run.servo_angle_rad,
            pressure_kpa=self.calibration.pressure.to_kpa(run.pressure_counts),
            thrust_n=run.thrust_n,
            pressure_counts=run.pressure_counts,
            load_counts=run.load_counts,
            sample_rate_hz=run.sample_rate_hz,
            waveform=run.waveform,
            length_m=self.params.length_m,
            truth=run.truth,
            source=f"twin:{self.params.material}",
        )

    def run_commanded(
        self,
        commanded_rad: NDArray[np.float64],
        sample_rate_hz: float = 1000.0,
        trial_index: int = 0,
        waveform: Waveform | None = None,
    ) -> TwinRun:
        """Play an arbitrary commanded trajectory (one goal per sample), e.g. a training run.

        With a ``waveform`` the truth's metrics are taken over its whole steady-state cycles;
        without one, over the whole run.
        """
        servo, phi, _dphi, thrust = self.simulate(commanded_rad, sample_rate_hz)
        t = np.arange(servo.shape[0]) / sample_rate_hz
        p_kpa, pressure_counts, load_counts, theta = self.sensor_streams(
            servo, phi, thrust, sample_rate_hz, trial_index
        )
        truth = self.ground_truth(t, servo, phi, thrust, waveform)
        return TwinRun(
            t_s=t,
            commanded_angle_rad=np.asarray(commanded_rad, dtype=np.float64),
            servo_angle_rad=servo,
            pressure_counts=pressure_counts,
            load_counts=load_counts,
            thrust_n=thrust,
            truth=truth,
            sample_rate_hz=float(sample_rate_hz),
            waveform=waveform,
            pressure_kpa=p_kpa,
            joint_angles_rad=theta,
        )

    def sensor_streams(
        self,
        servo: NDArray[np.float64],
        phi: NDArray[np.float64],
        thrust: NDArray[np.float64],
        sample_rate_hz: float,
        trial_index: int = 0,
    ) -> tuple[NDArray[np.float64], NDArray[np.int32], NDArray[np.int32], NDArray[np.float64]]:
        """Sensors on a simulated motion: analogue kPa (n, 3), pressure counts (n, 3), load
        counts (n,) and the joint bending angles (n, links) they were computed from."""
        if int(trial_index) != trial_index or trial_index < 0:
            raise ValueError(f"trial_index must be a non-negative integer, got {trial_index!r}")
        theta = np.diff(np.concatenate([servo[:, None], phi], axis=1), axis=1)
        rng = np.random.default_rng(
            np.random.SeedSequence(self.seed, spawn_key=(1, int(trial_index)))
        )
        p_kpa = sensors.pressure_kpa(
            theta,
            float(self.chain.lengths[0]),
            sample_rate_hz,
            self.params,
            self.seal_offsets_kpa,
            rng,
        )
        pressure_counts, load_counts = sensors.sensor_counts(
            p_kpa, thrust, self.params, self.calibration, self.load_offset_counts, rng
        )
        return p_kpa, pressure_counts, load_counts, theta

    def camera_labels(
        self,
        t_s: NDArray[np.float64],
        servo: NDArray[np.float64],
        phi: NDArray[np.float64],
        fps: float = CAMERA_FPS,
    ) -> tuple[NDArray[np.float64], ...]:
        """Camera-clock frame times, affine q (m, 2), cubic c (m, 3), base angle (m,).

        The true centerline at each frame (the state interpolated between samples) in the
        root frame, fitted with estimators.shape's fits, as the video pipeline would.
        """
        from estimators.shape import fit_affine, fit_polynomial

        if not fps > 0:
            raise ValueError(f"fps must be > 0, got {fps!r}")
        t_cam = np.arange(0.0, t_s[-1] + 1e-12, 1.0 / fps)
        rel = phi - servo[:, None]
        rel_cam = np.stack([np.interp(t_cam, t_s, rel[:, j]) for j in range(rel.shape[1])], 1)
        base_cam = np.interp(t_cam, t_s, servo)
        pts = physics.centerline(self.chain.lengths, rel_cam)[:, 1:, :]
        q = fit_affine(pts, self.params.length_m)
        c = fit_polynomial(pts, self.params.length_m)
        return t_cam, q, c, base_cam

    def ground_truth(
        self,
        t: NDArray[np.float64],
        servo: NDArray[np.float64],
        phi: NDArray[np.float64],
        thrust: NDArray[np.float64],
        waveform: Waveform | None,
    ) -> GroundTruth:
        """The truth of a motion: samples at ``t`` (device time from the wave's start) of the
        servo angle, the chain's state and the thrust (from run_waveform, or from the
        co-simulation's stepped plant)."""
        from estimators.metrics import cycle_window

        t_cam, q, c, base_cam = self.camera_labels(t, servo, phi)
        if waveform is not None:
            window = cycle_window(
                t, waveform.frequency_hz, waveform.warmup_cycles, waveform.measured_cycles
            )
            start, stop = window.start_s, window.stop_s
        else:
            start, stop = 0.0, float(t[-1]) + 0.5 / (t[1] - t[0])
        f_hz = waveform.frequency_hz if waveform else None
        cand = candidate_metrics(
            self.chain.lengths, self.params.length_m, t, servo, phi, thrust, start, stop, f_hz
        )
        project = project_metrics(cand)
        return GroundTruth(
            t_s=t_cam,
            q=q,
            poly_c=c,
            base_angle_rad=base_cam,
            twi=project["twi"],
            tip_deflection_rad=project["tip_deflection"],
            thrust_mean_n=project["thrust_mean"],
            extra=cand,
        )

    def true_metrics(
        self,
        frequency_hz: float,
        amplitude_rad: float,
        *,
        warmup_cycles: int = 3,
        measured_cycles: int = 6,
        sample_rate_hz: float = 1000.0,
        offset_rad: float = 0.0,
    ) -> dict[str, float]:
        """Noise-free metrics of a triangle wave: ``twi``, ``tip_deflection``, ``thrust_mean``
        under the project's default definition, plus every candidate (twin_metrics.py)."""
        wave = Waveform(
            float(frequency_hz),
            float(amplitude_rad),
            float(offset_rad),
            warmup_cycles=warmup_cycles,
            measured_cycles=measured_cycles,
        )
        n = max(2, round(wave.duration_s * sample_rate_hz))
        t = np.arange(n) / sample_rate_hz
        servo, phi, _dphi, thrust = self.simulate(wave.angle(t), sample_rate_hz)
        from estimators.metrics import cycle_window

        window = cycle_window(t, wave.frequency_hz, wave.warmup_cycles, wave.measured_cycles)
        lengths, length = self.chain.lengths, self.params.length_m
        cand = candidate_metrics(
            lengths, length, t, servo, phi, thrust, window.start_s, window.stop_s, wave.frequency_hz
        )
        return {**project_metrics(cand), **cand}


def _check_rate(sample_rate_hz: float) -> None:
    if not (math.isfinite(sample_rate_hz) and sample_rate_hz > 0):
        raise ValueError(f"sample_rate_hz must be a finite rate > 0, got {sample_rate_hz!r}")
