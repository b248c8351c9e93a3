"""The robot's twin against the paper's Figs. 6 and 7: ``python -m benchmarks.robot_study``.

Prints, at 20 and 30 deg over 1-7 Hz: on the rod, the sensorised tentacle's true tip
deflection and the shipped tank-trained estimator's (Fig. 6; its error); swimming free, the
steady speed and the distance in 15 s (Fig. 7), and the amplitude the servo reached.
The numbers are in docs/twin-calibration.md, "The swimming robot".
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from benchmarks._table import print_table
from drivers.sim.robot import RobotTwin, static_trial, steady_speed_m_s

FREQUENCIES = (1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0)


def static_rows(robot: RobotTwin, amplitude_deg: float) -> list[list[object]]:
    from estimators.estimator import FrozenEstimator
    from estimators.metrics import score_trial

    estimator = FrozenEstimator.load(f"{robot.params.material}-affine")
    rows: list[list[object]] = []
    for f in FREQUENCIES:
        run = static_trial(robot, f, math.radians(amplitude_deg), trial_index=int(f))
        rec = robot.twin.recording_of(run)
        scores = score_trial(estimator.estimate(rec), rec.t_s, rec.thrust_n, f, 2, 10)
        truth = run.truth.tip_deflection_rad
        error = 100 * (scores.tip_deflection_rad - truth) / truth
        rows.append(
            [f, amplitude_deg, math.degrees(truth), math.degrees(scores.tip_deflection_rad), error]
        )
    return rows


def free_rows(robot: RobotTwin, amplitude_deg: float) -> list[list[object]]:
    rows: list[list[object]] = []
    for f in FREQUENCIES:
        run = robot.swim(f, math.radians(amplitude_deg), 15.0, "free")
        reached = math.degrees(float(np.ptp(run.servo_angle_rad[run.t_s >= 5.0]))) / 2
        speed = 100 * steady_speed_m_s(run)
        rows.append([f, amplitude_deg, speed, 100 * float(run.position_m[-1]), reached])
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--material", default="dragonskin")
    args = parser.parse_args(argv)
    from drivers.sim.robot import RobotParams

    robot = RobotTwin(RobotParams(material=args.material), seed=1)
    static = [row for a in (20.0, 30.0) for row in static_rows(robot, a)]
    print_table(
        "On the rod (Fig. 6): tip deflection of the sensorised tentacle",
        ["f Hz", "A deg", "truth deg", "estimator deg", "error %"],
        static,
    )
    free = [row for a in (20.0, 30.0) for row in free_rows(robot, a)]
    print_table(
        "Swimming free (Fig. 7): steady speed, distance in 15 s, amplitude reached",
        ["f Hz", "A deg", "speed cm/s", "distance cm", "servo reached deg"],
        free,
    )


if __name__ == "__main__":
    main()
