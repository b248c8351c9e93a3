"""The robot twin's own swimming speed, for tests: the body's speed, not the position channel.

``true_speed`` plays the free robot straight from ``drivers.sim.robot.RobotTwin`` (no rig, no
protocol, no campaign code) and averages the body's own speed over the last seconds of a
swim long enough to be steady; ``dense_sweep`` does it on a regular grid of a box.
"""

from __future__ import annotations

import math

import numpy as np

from drivers.sim.robot import RobotTwin, steady_speed_m_s

SWIM_S = 8.0  # the body is at its speed within ~2 s at the slowest (1 Hz)
STEADY_S = 4.0


def true_speed(robot: RobotTwin, frequency_hz: float, amplitude_deg: float) -> float:
    """The twin's steady swimming speed (m/s) at one setting (offset A/2, the robot's own)."""
    run = robot.swim(frequency_hz, math.radians(amplitude_deg), SWIM_S, "free")
    return steady_speed_m_s(run, STEADY_S)


def dense_sweep(
    robot: RobotTwin,
    frequencies_hz: np.ndarray,
    amplitudes_deg: np.ndarray,
    max_speed_deg_s: float,
) -> list[tuple[float, float, float]]:
    """(f, A, speed) at every grid setting the servo speed limit ``4 A f`` lets play."""
    return [
        (float(f), float(a), true_speed(robot, float(f), float(a)))
        for f in frequencies_hz
        for a in amplitudes_deg
        if 4.0 * a * f <= max_speed_deg_s + 1e-9
    ]
