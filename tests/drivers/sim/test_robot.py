"""The three-tentacle robot's twin against the paper's facts (issue 30) and a closed form.

The paper (Sec. IV-C, Figs. 6-7): on the rod, the sensorised tentacle's tip deflection rises
with frequency and plateaus near 5 Hz (20 deg); swimming free, the robot's speed rises with
frequency to a plateau near 5 Hz, about 7 cm/s (101 cm in 15 s), and falls at 7 Hz (94 cm);
30 deg is not reachable beyond 5 Hz by its servos; its fastest swim is 9.5 cm/s (abstract).
Two of the robot's parameters are calibrated to two of these (docs/twin-calibration.md, "The
swimming robot"); the tests hold the twin to all of them, and the stream the tentacles meet
to a quadrature of skin friction on a straight tentacle.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy.integrate import quad

from drivers.sim import physics
from drivers.sim.robot import RobotParams, RobotTwin, static_metrics, steady_speed_m_s

FREQUENCIES = (1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0)


@pytest.fixture(scope="module")
def robot() -> RobotTwin:
    return RobotTwin()


@pytest.fixture(scope="module")
def free_20(robot: RobotTwin) -> dict[float, tuple[float, float]]:
    """(steady speed m/s, distance in 15 s m) at 20 deg, per frequency."""
    out = {}
    for f in FREQUENCIES:
        run = robot.swim(f, math.radians(20), 15.0, "free")
        out[f] = (steady_speed_m_s(run), float(run.position_m[-1]))
    return out


def test_on_the_rod_the_tip_deflection_rises_then_plateaus_near_5_hz(robot: RobotTwin) -> None:
    tip = {f: static_metrics(robot, f, math.radians(20))["tip_deflection"] for f in FREQUENCIES}
    rising = [tip[f] for f in (1.0, 2.0, 3.0, 4.0)]
    assert all(b > a for a, b in itertools.pairwise(rising)), tip
    peak = max(tip, key=lambda f: tip[f])
    assert 4.0 <= peak <= 5.0, tip
    assert tip[4.0] == pytest.approx(tip[5.0], rel=0.05), tip  # the plateau


def test_free_swimming_speed_rises_to_a_plateau_near_5_hz_and_falls_at_7(
    free_20: dict[float, tuple[float, float]],
) -> None:
    speed = {f: v[0] for f, v in free_20.items()}
    rising = [speed[f] for f in (1.0, 2.0, 3.0, 4.0, 5.0)]
    assert all(b > a for a, b in itertools.pairwise(rising)), speed
    assert speed[6.0] == pytest.approx(speed[5.0], rel=0.06), speed  # the plateau
    assert speed[7.0] < min(speed[5.0], speed[6.0]), speed
    # Of the order of the paper's: about 7 cm/s, 101 cm in 15 s at 5 Hz; 94 cm at 7 Hz.
    assert 0.05 <= speed[5.0] <= 0.09
    assert 0.85 <= free_20[5.0][1] <= 1.2
    assert free_20[7.0][1] / free_20[5.0][1] == pytest.approx(94 / 101, abs=0.04)


def test_30_deg_is_out_of_the_servos_reach_past_5_hz(robot: RobotTwin) -> None:
    def reached_deg(f: float) -> float:
        run = robot.swim(f, math.radians(30), 3.0, "static")
        last = run.servo_angle_rad[run.t_s >= 1.0]  # past the start-up
        return math.degrees(float(np.ptp(last))) / 2

    for f in (1.0, 2.0, 3.0, 4.0):  # reached (an accel-limited loop overshoots a little)
        assert reached_deg(f) >= 0.95 * 30.0, f
    for f in (6.0, 7.0):
        assert reached_deg(f) < 0.85 * 30.0, f
    fastest = max(
        steady_speed_m_s(robot.swim(f, math.radians(a), 15.0)) for a in (20, 30) for f in (3, 4, 5)
    )
    assert fastest == pytest.approx(0.095, rel=0.15)  # the abstract's 9.5 cm/s


def test_a_straight_tentacle_in_a_stream_feels_the_skin_friction_of_a_quadrature() -> None:
    """The servo held at 0 in a stream along the axis: no normal force, the chain stays
    straight, and the axial force is skin friction, 1/2 rho Cf pi U^2 times the integral of
    the diameter over the length (scipy's quad over the taper)."""
    twin = RobotTwin().twin
    p = twin.params
    n, rate = 400, 1000.0
    beta, dbeta, nsub, dt = twin.servo_motion(np.zeros(n), rate, None)
    chain = twin.chain
    for stream in (0.05, 0.2):
        phi, _dphi, thrust = physics.integrate(
            np.zeros(chain.n), np.zeros(chain.n), beta, dbeta, nsub, dt,
            *physics.kernel_args(chain, stream),
        )  # fmt: skip
        assert np.max(np.abs(phi)) < 1e-12
        wetted, _ = quad(
            lambda s: float(physics.diameter(s, p.length_m, p.root_diameter_m, p.tip_diameter_m)),
            0.0,
            p.length_m,
        )
        friction = 0.5 * p.fluid_density_kg_m3 * p.friction_coefficient * math.pi * wetted
        assert thrust[-1] == pytest.approx(-friction * stream**2, rel=1e-6)


def test_bad_robot_settings_name_what_is_wrong() -> None:
    with pytest.raises(ValueError, match="material"):
        RobotParams(material="rubber")
    with pytest.raises(ValueError, match="configuration"):
        RobotTwin().swim(2.0, 0.3, 1.0, "tethered")
