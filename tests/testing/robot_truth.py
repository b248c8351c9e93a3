"""The robot twin's own swimming speed, for tests: the body's speed, not the position channel.

``true_speed`` plays the free robot straight from ``drivers.sim.robot.RobotTwin`` (no rig, no
protocol, no campaign code) and averages the body's own speed over the last seconds of a
swim long enough to be steady; ``dense_sweep`` does it on a regular grid of a box.
``parked_speed`` and ``parked_best`` start each swim as the robot's board does, from the
servo parked at neutral (the truth of a campaign on the compiled firmware).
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


# A trial on the robot's board starts from the park: the servo at neutral (tare, settle),
# then the wave from its offset. The robot twin's tentacles remember how they started (their
# friction): from the park the steady speed differs from a swim begun at rest on the wave's
# first command (``true_speed``, what sim:// plays) by up to 7 % (4.92 Hz, 21.7 deg: 0.0829
# against 0.0777 m/s). The firmware's truth is the twin started as the firmware starts.
PARK_S = 0.5
PARKED_SWIM_S = 4.0  # from the park the body is at its speed within 1 s (0.4 % at 2 Hz)
PARKED_STEADY_S = 2.0  # the last whole strokes within these seconds are averaged


def parked_speed(robot: RobotTwin, frequency_hz: float, amplitude_deg: float) -> float:
    """The twin's steady swimming speed (m/s) when the wave starts from the servo parked at
    neutral and at rest, as on the robot's board (offset A/2): the body's mean speed over
    the last whole strokes of ``PARKED_STEADY_S``."""
    a = math.radians(amplitude_deg)
    wave = robot.waveform(frequency_hz, a, math.ceil(PARKED_SWIM_S * frequency_hz))
    park = np.zeros(round(PARK_S * 1000))
    swim = wave.angle(np.arange(round(PARKED_SWIM_S * 1000)) / 1000.0)
    run = robot.play(np.concatenate([park, swim]), "free", 1000.0)
    strokes = max(1, math.floor(PARKED_STEADY_S * frequency_hz)) / frequency_hz
    keep = run.t_s >= run.t_s[-1] - strokes
    return float(np.mean(run.speed_m_s[keep]))


def parked_best(
    robot: RobotTwin, box: tuple[float, float, float, float], max_speed_deg_s: float
) -> tuple[float, float, float]:
    """The fastest (f, A, speed) of ``parked_speed`` in the box (f_lo, f_hi, A_lo, A_hi) under
    the servo's ``4 A f`` limit: a sweep every 0.5 Hz and 2.5 deg, then every 0.125 Hz and
    0.625 deg around the sweep's best."""
    f_lo, f_hi, a_lo, a_hi = box

    def sweep(fs: np.ndarray, amps: np.ndarray) -> list[tuple[float, float, float]]:
        return [
            (float(f), float(a), parked_speed(robot, float(f), float(a)))
            for f in fs
            for a in amps
            if f_lo <= f <= f_hi and a_lo <= a <= a_hi and 4.0 * a * f <= max_speed_deg_s + 1e-9
        ]

    coarse = sweep(np.arange(f_lo, f_hi + 1e-9, 0.5), np.arange(a_lo, a_hi + 1e-9, 2.5))
    f0, a0, _ = max(coarse, key=lambda p: p[2])
    fine = sweep(f0 + np.arange(-3, 4) * 0.125, a0 + np.arange(-3, 4) * 0.625)
    return max([*coarse, *fine], key=lambda p: p[2])
