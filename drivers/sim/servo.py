"""The pitching servo: a position loop with a speed limit and an acceleration limit.

A hobby/Dynamixel-class servo tracks its goal with a proportional speed command, saturated at
its top speed and slewed at its top acceleration. Asked for more than it has (a triangle of
30 deg above ~5 Hz needs more than 10.5 rad/s), it falls behind and cuts the corners: the
wave it actually plays is smaller and later than the one commanded. That actual angle is what
drives the tentacle and what the encoder reports.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray


@njit(cache=True)
def _servo_kernel(goal, theta0, dt, gain, vmax, amax, v0):
    steps = goal.shape[0]
    theta = np.empty(steps)
    rate = np.empty(steps)
    th = theta0
    v = v0
    dv_max = amax * dt
    for s in range(steps):
        v_des = gain * (goal[s] - th)
        v_des = min(max(v_des, -vmax), vmax)
        dv = min(max(v_des - v, -dv_max), dv_max)
        v += dv
        theta[s] = th
        rate[s] = v
        th += v * dt
    return theta, rate


def servo_track(
    goal_rad: NDArray[np.float64],
    dt_s: float,
    *,
    gain_per_s: float,
    max_speed_rad_s: float,
    max_accel_rad_s2: float,
    theta0_rad: float | None = None,
    rate0_rad_s: float = 0.0,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Servo angle at the start of each step and its (constant) rate over the step.

    ``goal_rad[s]`` is the goal during step s of length ``dt_s``. The servo starts at
    ``theta0_rad`` (default: the first goal) moving at ``rate0_rad_s`` (default: at rest;
    a stepped caller passes the last rate to continue a motion). The angle is piecewise
    linear in time, so a caller integrating the tentacle inside a step knows the base angle
    exactly.
    """
    goal = np.ascontiguousarray(goal_rad, dtype=np.float64)
    if goal.ndim != 1 or goal.size == 0:
        raise ValueError(f"goal_rad must be a non-empty 1-D array, got shape {goal.shape}")
    if not np.all(np.isfinite(goal)):
        raise ValueError("goal_rad holds NaN or infinite values")
    for name, value in (
        ("dt_s", dt_s),
        ("gain_per_s", gain_per_s),
        ("max_speed_rad_s", max_speed_rad_s),
        ("max_accel_rad_s2", max_accel_rad_s2),
    ):
        if not value > 0:
            raise ValueError(f"{name} must be > 0, got {value!r}")
    if gain_per_s * dt_s >= 1.0:
        raise ValueError(f"servo loop unstable: gain_per_s * dt_s = {gain_per_s * dt_s} >= 1")
    start = float(goal[0]) if theta0_rad is None else float(theta0_rad)
    return _servo_kernel(
        goal,
        start,
        float(dt_s),
        float(gain_per_s),
        float(max_speed_rad_s),
        float(max_accel_rad_s2),
        float(rate0_rad_s),
    )
