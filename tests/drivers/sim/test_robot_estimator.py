"""The tank-trained estimator carried over to the robot (issue 30, the paper's Fig. 6).

The shipped Dragon Skin estimator was trained on tank trials (symmetric waves, the tank's
servo); on the robot the same tentacle plays waves offset by A/2 on a slower servo. The truth
is the twin's own tip deflection of the sensorised tentacle (its centreline, fitted as the
overhead camera's would be); the paper's estimator stayed within 8.6 % of its camera at
every frequency of the static sweep (1-7 Hz, 20 deg); the goal here is 5 %.
"""

from __future__ import annotations

import math

import pytest

from drivers.sim.robot import RobotTwin, static_trial
from estimators.estimator import FrozenEstimator
from estimators.metrics import score_trial

GOAL = 0.05  # the paper's own: 0.086


@pytest.mark.parametrize("frequency_hz", [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0])
def test_tip_deflection_on_the_rod_within_5_percent_of_the_truth(frequency_hz: float) -> None:
    estimator = FrozenEstimator.load("dragonskin-affine")
    robot = RobotTwin(seed=1)
    run = static_trial(robot, frequency_hz, math.radians(20), trial_index=int(frequency_hz))
    rec = robot.twin.recording_of(run)
    shape = estimator.estimate(rec)
    assert not shape.out_of_distribution
    scores = score_trial(shape, rec.t_s, rec.thrust_n, frequency_hz, 2, 10)
    truth = run.truth.tip_deflection_rad
    assert abs(scores.tip_deflection_rad - truth) / truth < GOAL
