"""The paper's second system: a squid-like robot of three tentacles on one controller.

One of the three is sensorised; all three play the same wave, offset by ``A/2`` (the paper:
"the parameterized controller is offset A/2 degrees so that the interference between the
tentacles is minimized"). Read here as a shift of the wave's centre by half its amplitude,
outward in each tentacle's own radial plane: the tentacles sit at 120 deg around the body
and swing from -A/2 to 3A/2 about their rest axis, so two neighbours never swing into each
other's sweep at once. By that symmetry their sideways forces cancel and the body feels
three times one tentacle's force along its axis.

Two configurations (the paper's Fig. 5):

- ``static``: the body on a rod; no flow. The sensorised tentacle is the tank's twin with the
  robot's servo and the offset.
- ``free``: the body on guiding strings moves along its axis under the tentacles' thrust
  against a lumped resistance (body, floats, tether, strings), ``1/2 rho CdA U|U|``, with its
  mass and added mass; the tentacles meet the incoming stream ``U``
  (:func:`drivers.sim.physics.integrate`'s ``flow``), updated every ``BODY_STEP_S``.

What the paper does not give is assumed and calibrated to what it does give
(docs/twin-calibration.md, "The swimming robot"): the resistance CdA to the 7 cm/s at
5 Hz, 20 deg; the robot servo's speed limit to "30 deg not reachable beyond 5 Hz".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from drivers.sim import physics
from drivers.sim.presets import PRESETS, WATER_DENSITY_KG_M3
from drivers.sim.twin import Twin
from drivers.waveform import Waveform

Configuration = Literal["static", "free"]
CONFIGURATIONS: tuple[str, ...] = ("static", "free")
BODY_STEP_S = 0.005  # the body's speed changes over ~0.5 s: 5 ms steps resolve it


@dataclass(frozen=True)
class RobotParams:
    """The robot: its tentacles' material and its own body and servos (SI units)."""

    material: str = "dragonskin"
    tentacles: int = 3
    offset_fraction: float = 0.5  # the controller's offset as a fraction of A
    # 30 deg is not reachable beyond 5 Hz (Fig. 7): 4 * 30 deg * 5 Hz = 600 deg/s.
    servo_max_speed_rad_s: float = math.radians(600.0)
    # Calibrated: the speed at 20 deg falls from 5 to 7 Hz (101 to 94 cm in 15 s, Fig. 7);
    # the tank's servo (2500 rad/s^2) keeps it rising. It also rounds the wave's corners.
    servo_max_accel_rad_s2: float = 550.0
    servo_gain_per_s: float = 250.0
    body_mass_kg: float = 1.2  # body, electronics, floats (assumed; neutrally buoyant)
    body_added_mass_kg: float = 0.3  # about a quarter of the displaced water (assumed)
    resistance_cda_m2: float = 0.23  # calibrated: about 7 cm/s at 5 Hz, 20 deg (Fig. 7)
    fluid_density_kg_m3: float = WATER_DENSITY_KG_M3

    def __post_init__(self) -> None:
        if self.material not in PRESETS:
            raise ValueError(f"robot material {self.material!r}: choose from {sorted(PRESETS)}")
        if not 1 <= self.tentacles <= 8:
            raise ValueError(f"robot tentacles {self.tentacles}: expected 1 to 8")
        for name in ("body_mass_kg", "resistance_cda_m2", "servo_max_speed_rad_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"robot {name} must be > 0, got {getattr(self, name)}")


@dataclass(frozen=True)
class RobotRun:
    """One swim: the sensorised tentacle's motion and the body's, at the sample instants."""

    t_s: NDArray[np.float64]
    commanded_angle_rad: NDArray[np.float64]
    servo_angle_rad: NDArray[np.float64]
    phi: NDArray[np.float64]  # (n, links) the sensorised tentacle's link angles
    thrust_n: NDArray[np.float64]  # (n,) one tentacle's axial force (+ pushes the body ahead)
    speed_m_s: NDArray[np.float64]  # (n,) the body's (0 when static)
    position_m: NDArray[np.float64]  # (n,) distance travelled from the start
    configuration: str


class RobotTwin:
    """The robot's twin: ``swim(f, A, seconds)`` in the static or the free configuration."""

    def __init__(self, params: RobotParams | None = None, seed: int = 0) -> None:
        self.params = params or RobotParams()
        p = self.params
        tentacle = replace(
            PRESETS[p.material],
            servo_max_speed_rad_s=p.servo_max_speed_rad_s,
            servo_max_accel_rad_s2=p.servo_max_accel_rad_s2,
            servo_gain_per_s=p.servo_gain_per_s,
        )
        self.twin = Twin(tentacle, seed=seed)  # the sensorised tentacle, on the robot's servo

    def waveform(self, frequency_hz: float, amplitude_rad: float, cycles: int) -> Waveform:
        offset = self.params.offset_fraction * amplitude_rad
        return Waveform(
            frequency_hz, amplitude_rad, offset, warmup_cycles=0, measured_cycles=cycles
        )

    def swim(
        self,
        frequency_hz: float,
        amplitude_rad: float,
        duration_s: float,
        configuration: str = "free",
        sample_rate_hz: float = 1000.0,
    ) -> RobotRun:
        if configuration not in CONFIGURATIONS:
            raise ValueError(f"configuration {configuration!r}: choose from {CONFIGURATIONS}")
        cycles = max(1, math.ceil(duration_s * frequency_hz))
        wave = self.waveform(frequency_hz, amplitude_rad, cycles)
        n = max(2, round(duration_s * sample_rate_hz))
        return self.play(wave.angle(np.arange(n) / sample_rate_hz), configuration, sample_rate_hz)

    def play(
        self, commanded_rad: NDArray[np.float64], configuration: str, sample_rate_hz: float
    ) -> RobotRun:
        """A commanded angle held per sample (the offset already in it, as the host sends)."""
        if configuration not in CONFIGURATIONS:
            raise ValueError(f"configuration {configuration!r}: choose from {CONFIGURATIONS}")
        cmd = np.asarray(commanded_rad, dtype=np.float64)
        t = np.arange(cmd.size) / sample_rate_hz
        if configuration == "static":
            servo, phi, _dphi, thrust = self.twin.simulate(cmd, sample_rate_hz)
            zeros = np.zeros(cmd.size)
            return RobotRun(t, cmd, servo, phi, thrust, zeros, zeros.copy(), configuration)
        return self._free(t, cmd, sample_rate_hz)

    def _free(
        self, t: NDArray[np.float64], cmd: NDArray[np.float64], sample_rate_hz: float
    ) -> RobotRun:
        """The body and the tentacles stepped together: the stream the tentacles meet is the
        body's speed at the step's start (the body changes speed ~100x slower than a stroke)."""
        p, twin = self.params, self.twin
        beta, dbeta, nsub, dt = twin.servo_motion(cmd, sample_rate_hz, None)
        n = cmd.size
        chunk = max(1, round(BODY_STEP_S * sample_rate_hz))
        still = physics.kernel_args(twin.chain)[:-1]  # all but the stream, set per step
        phi = np.empty((n, twin.chain.n))
        thrust = np.empty(n)
        speed = np.zeros(n)
        position = np.zeros(n)
        phi0, dphi0 = np.full(twin.chain.n, float(cmd[0])), np.zeros(twin.chain.n)
        inertia = p.body_mass_kg + p.body_added_mass_kg
        half_rho_cda = 0.5 * p.fluid_density_kg_m3 * p.resistance_cda_m2
        u = x = 0.0
        for s0 in range(0, n - 1, chunk):
            s1 = min(s0 + chunk, n - 1)
            window = slice(s0 * nsub, s1 * nsub)
            constants = (*still, u)
            ph, dph, th = physics.integrate(
                phi0, dphi0, beta[window], dbeta[window], nsub, dt, *constants
            )
            phi[s0 : s1 + 1], thrust[s0 : s1 + 1] = ph, th
            speed[s0 : s1 + 1], position[s0 : s1 + 1] = u, x
            phi0, dphi0 = ph[-1].copy(), dph[-1].copy()
            span = (s1 - s0) / sample_rate_hz
            force = p.tentacles * float(np.mean(th[:-1])) - half_rho_cda * u * abs(u)
            x += u * span  # semi-implicit Euler: position with the speed the step began with
            u += force / inertia * span
        speed[-1], position[-1] = u, x
        servo = np.append(beta[::nsub], beta[-1] + dbeta[-1] * dt)
        return RobotRun(t, cmd, servo, phi, thrust, speed, position, "free")


def static_metrics(robot: RobotTwin, frequency_hz: float, amplitude_rad: float) -> dict[str, float]:
    """The sensorised tentacle's noise-free metrics on the robot held still (the rod)."""
    offset = robot.params.offset_fraction * amplitude_rad
    return robot.twin.true_metrics(frequency_hz, amplitude_rad, offset_rad=offset)


def static_trial(
    robot: RobotTwin, frequency_hz: float, amplitude_rad: float, trial_index: int
) -> Any:
    """One recorded trial on the rod (2 warm-up, 10 measured cycles at 1 kHz), as the tank's
    trials are recorded: a ``TwinRun`` with the sensorised tentacle's counts and truth."""
    offset = robot.params.offset_fraction * amplitude_rad
    wave = Waveform(frequency_hz, amplitude_rad, offset, warmup_cycles=2, measured_cycles=10)
    return robot.twin.run_waveform(wave, 1000.0, trial_index=trial_index)


def steady_speed_m_s(run: RobotRun, last_s: float = 5.0) -> float:
    """The body's mean speed over the run's last ``last_s`` seconds (whole strokes averaged)."""
    keep = run.t_s >= run.t_s[-1] - last_s
    return float(np.mean(run.speed_m_s[keep]))
