"""The robot's stepped plant (drivers/sim/robot_cosim.py), what the compiled firmware's
servo pins drive, against the robot twin's batch swim (drivers.sim.robot.RobotTwin.play):
the same wave, one tick at a time, gives the same body.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.sim.robot import RobotTwin
from drivers.sim.robot_cosim import START_M, SteppedRobot, goals_of_widths
from drivers.waveform import Waveform


@pytest.mark.parametrize(("f", "a_deg"), [(4.0, 30.0), (6.2, 16.5)])
def test_the_stepped_robot_swims_as_the_twin(f: float, a_deg: float) -> None:
    a = math.radians(a_deg)
    t = np.arange(1500) / 1000.0
    cmd = Waveform(f, a, a / 2, 0, math.ceil(1.5 * f)).angle(t)
    twin = RobotTwin(seed=1).play(cmd, "free", 1000.0)
    robot = SteppedRobot(RobotTwin(seed=1), "free")
    for tentacle in (robot.sensed, *robot.others):  # at rest on the first command, as the twin
        tentacle.theta = float(cmd[0])
        tentacle.phi[:] = cmd[0]
    steps = [robot.step([c, c, c]) for c in cmd]
    x = np.array([s.position_m for s in steps])
    # The twin holds the body's position over each 5 ms step; the stepped plant moves it on
    # within the step: apart by at most the speed times 5 ms, and together at each step's end.
    assert x[-1] == pytest.approx(twin.position_m[-1], rel=2e-3)
    held = np.max(np.abs(twin.speed_m_s)) * 0.005
    assert np.max(np.abs(x - twin.position_m)) <= held + 1e-6
    ends = np.arange(0, cmd.size - 1, 5)
    assert x[ends] == pytest.approx(twin.position_m[ends], abs=1e-5)
    volts = np.array([s.position_v for s in steps])
    assert volts == pytest.approx(5.0 * (START_M + x) / 2.0)  # the 2 m draw-wire on AVcc


def test_pulse_widths_are_servo_goals() -> None:
    assert goals_of_widths([1500.0, 2500.0, 500.0, 0.0]) == pytest.approx(
        [0.0, math.pi / 2, -math.pi / 2, 0.0]
    )
