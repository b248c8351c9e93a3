"""The robot as the compiled firmware's plant: ``simavr://PRESET?robot=free|static``.

The robot build of the firmware (docs/firmware.md, "The robot build") drives three servo
outputs, D9, D10 and D11, and reads a draw-wire position sensor on A4. :class:`SteppedRobot`
advances, one tick of ``TICK_S`` at a time, what :class:`drivers.sim.robot.RobotTwin` plays
for a whole wave: each tentacle on its own servo from its own pin's pulses (the sensorised
one, on D9, with its sensors: :class:`drivers.sim.plant.SteppedPlant`; the other two bare),
all three meeting the body's stream, and the body on its guide stepped every
``BODY_STEP_S`` under their summed thrust against its resistance, as ``RobotTwin._free``
does. On the rod (``static``) the body stays put and the load cell reads the three
tentacles' axial force.

The lab puts the robot back at ``START_M`` along its guide, at rest, when the host parks it
(:meth:`SteppedRobot.restart_body`, on a PARK on the wire: the end of every trial); each
wave then starts with the body at rest where it is and the tentacles at rest, straight on
their servos (parked at neutral), as the twin starts every swim (:meth:`start_swim`, when the
wire shows the wave's START_WAVE acknowledged, a millisecond or two into the wave).
The twin's tentacles remember how they started (their joints' friction): left as the last
trial left them, the same setting swims up to 5 % slower or faster from trial to trial;
``sim://`` starts each swim afresh, and so does this plant.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from drivers.sim import physics
from drivers.sim.plant import ADC_FULL_SCALE, SUPPLY_V, TICK_S, PinValues, SteppedPlant
from drivers.sim.robot import BODY_STEP_S, CONFIGURATIONS, RobotTwin
from drivers.sim.servo import _servo_kernel
from drivers.sim.twin import Twin

# The draw-wire sensor (firmware/src/config.h POSITION_FULL_SCALE_MM): 0 V at its zero,
# the supply at 2 m of wire drawn; the body starts each wave 0.1 m along it.
POSITION_FULL_SCALE_M = 2.0
START_M = 0.1
BODY_TICKS = round(BODY_STEP_S / TICK_S)


class BareTentacle:
    """A tentacle on its servo without sensors: the robot's two unsensorised ones."""

    def __init__(self, twin: Twin, kargs: tuple[object, ...], nsub: int) -> None:
        self.p = twin.params
        self.kargs, self.nsub, self.dt = kargs, nsub, TICK_S / nsub
        self.theta = self.rate = 0.0
        self.phi = np.zeros(twin.chain.n)
        self.dphi = np.zeros(twin.chain.n)

    def step(self, goal_rad: float) -> float:
        """The tick played with ``goal_rad`` held; the thrust (N) at its start."""
        p = self.p
        goal = np.full(self.nsub, float(goal_rad))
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
        self.theta = float(beta[-1] + dbeta[-1] * self.dt)
        self.rate = float(dbeta[-1])
        self.phi, self.dphi = phi[-1].copy(), dphi[-1].copy()
        return float(thrust[0])


@dataclass(frozen=True)
class RobotPins:
    """What the robot's board reads at one tick: the tank's pins and the position sensor."""

    pins: PinValues
    thrust_n: float  # the sensorised tentacle's, at the tick's start (its truth)
    position_v: float  # the draw-wire sensor's output
    position_m: float  # the body's distance from where the wave began


class SteppedRobot:
    """The robot's tentacles and body, advanced one tick per :meth:`step`."""

    def __init__(self, robot: RobotTwin, configuration: str) -> None:
        if configuration not in CONFIGURATIONS:
            raise ValueError(f"robot configuration {configuration!r}: choose from {CONFIGURATIONS}")
        self.robot, self.configuration = robot, configuration
        twin = robot.twin
        self.sensed = SteppedPlant(twin)
        self.still = self.sensed.kargs[:-1]  # all but the stream, set per body step
        n_other = robot.params.tentacles - 1
        self.others = [
            BareTentacle(twin, self.sensed.kargs, self.sensed.nsub) for _ in range(n_other)
        ]
        p = robot.params
        self.inertia = p.body_mass_kg + p.body_added_mass_kg
        self.half_rho_cda = 0.5 * p.fluid_density_kg_m3 * p.resistance_cda_m2
        self.ticks = 0
        self.restart_body()

    @property
    def servos(self) -> int:
        return 1 + len(self.others)

    def restart_body(self) -> None:
        """The body put back at rest at ``START_M`` along the guide (the host parked it)."""
        self.x = self.u = 0.0
        self._body_at_rest()

    def start_swim(self) -> None:
        """A wave starts: the body at rest where it is, each tentacle at rest, straight on its
        servo (parked at neutral): a trial of ``RobotTwin`` starts so. The body keeps its
        place, so the position input does not jump under a wave whose sample 0 it read."""
        tentacles: list[SteppedPlant | BareTentacle] = [self.sensed, *self.others]
        for t in tentacles:
            t.phi = np.full_like(t.phi, t.theta)
            t.dphi = np.zeros_like(t.dphi)
        self.x += self.u * self.ticks * TICK_S  # where the body is within its 5 ms step
        self._body_at_rest()

    def _body_at_rest(self) -> None:
        self.u = self.thrust_sum = 0.0
        self.ticks = 0
        self._set_stream(0.0)

    def _set_stream(self, u: float) -> None:
        kargs = (*self.still, float(u))
        self.sensed.kargs = kargs
        for t in self.others:
            t.kargs = kargs

    def step(self, goals_rad: list[float]) -> RobotPins:
        """The pins at this tick's start, then the tick played with each servo's goal held
        (``goals_rad[i]``: servo i's, D9 first)."""
        x_now = self.x + self.u * self.ticks * TICK_S
        pins, thrust0 = self.sensed.step(goals_rad[0])
        others = [t.step(g) for t, g in zip(self.others, goals_rad[1:], strict=True)]
        if self.configuration == "static":  # the rod's load cell: all the tentacles' force
            extra = round(sum(others) * self.sensed.cpn)
            pins = PinValues(pins.pot_v, pins.pressure_v, pins.load_counts + extra)
        else:
            self._body(thrust0 + sum(others))
        volts = SUPPLY_V * (START_M + x_now) / POSITION_FULL_SCALE_M
        return RobotPins(pins, thrust0, float(np.clip(volts, 0.0, SUPPLY_V)), x_now)

    def _body(self, thrust_n: float) -> None:
        """Every ``BODY_TICKS`` ticks, the body's semi-implicit Euler step (RobotTwin._free)."""
        self.thrust_sum += thrust_n
        self.ticks += 1
        if self.ticks < BODY_TICKS:
            return
        span = self.ticks * TICK_S
        force = self.thrust_sum / self.ticks - self.half_rho_cda * self.u * abs(self.u)
        self.x += self.u * span
        self.u += force / self.inertia * span
        self.thrust_sum, self.ticks = 0.0, 0
        self._set_stream(self.u)


def position_millivolts(volts: float) -> int:
    """The sensor's voltage as the harness takes it, rounded by the simulated ADC (plant.py's
    half-count convention)."""
    v = volts + 0.5 * SUPPLY_V / ADC_FULL_SCALE
    return int(np.rint(np.clip(v, 0.0, SUPPLY_V) * 1000))


def goals_of_widths(widths_us: NDArray[np.float64] | list[float]) -> list[float]:
    """Servo goals (rad) from pulse widths (1500 us neutral, 1000 us per 90 deg; 0: none)."""
    return [0.0 if w <= 0 else (w - 1500.0) / (1000.0 / (np.pi / 2)) for w in widths_us]
