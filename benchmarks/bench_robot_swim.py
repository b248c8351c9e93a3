"""The free robot's swimming speed: trials to within 2 % of the twin's best, BO against random.

``python -m benchmarks.bench_robot_swim [--seeds 10] [--budget 20]``

The landscape is the robot twin's own steady swimming speed (``drivers.sim.robot.RobotTwin``,
Dragon Skin tentacles, the controller offset A/2, free on its strings: the body's mean speed
over the last 4 s of an 8 s swim, noise-free), over the shipped campaign's space
(campaigns/robot-free-swim.yaml: 1 to 7 Hz, 10 to 30 deg, the robot servos' 4 A f <= 600
deg/s). The best is the largest speed of a dense sweep of that space (0.25 Hz by 1.25 deg,
the settings the speed limit lets play); a run reaches the target at the first trial whose
speed is >= 0.98 of it (``budget + 1``, shown ``>budget``, when it never does). Each arm is
the project's ``Proposer`` (ei_plus, exploration ratio 0.8, 4 initial settings, as the
campaign) and its ``random`` acquisition, on the same seeds. Evaluations are cached in
memory; the sweep in benchmarks/output/.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from benchmarks._table import print_table
from orchestrator.optimiser import Observation, Proposer, SearchSpace

TOLERANCE = 0.02
MAX_SPEED_DEG_S = 600.0
ARMS = ("ei_plus", "random")
SWIM_S, STEADY_S = 8.0, 4.0


def robot_space() -> SearchSpace:
    return SearchSpace.from_config(
        frequency={"min": 1.0, "max": 7.0, "unit": "hz"},
        amplitude={"min": 10.0, "max": 30.0},
        f0_hz=3.2,
        max_speed_deg_s=MAX_SPEED_DEG_S,
    )


class Speeds:
    """The twin's steady speed (m/s) at a setting, each simulated once."""

    def __init__(self) -> None:
        from drivers.sim.robot import RobotTwin

        self.robot = RobotTwin(seed=1)
        self.cache: dict[tuple[float, float], float] = {}

    def __call__(self, f_hz: float, a_deg: float) -> float:
        from drivers.sim.robot import steady_speed_m_s

        key = (round(f_hz, 9), round(a_deg, 9))
        if key not in self.cache:
            run = self.robot.swim(f_hz, math.radians(a_deg), SWIM_S, "free")
            self.cache[key] = steady_speed_m_s(run, STEADY_S)
        return self.cache[key]


def best_speed(speeds: Speeds) -> tuple[float, float, float]:
    """(f, A, speed) of the fastest setting of the dense sweep (cached in benchmarks/output)."""
    from pathlib import Path

    path = Path(__file__).resolve().parent / "output" / "robot_swim_sweep.npz"
    if path.exists():
        with np.load(path, allow_pickle=False) as z:
            f_hz, a_deg, v = z["f_hz"], z["a_deg"], z["speed"]
    else:
        grid = [
            (float(f), float(a))
            for f in np.arange(1.0, 7.0001, 0.25)
            for a in np.arange(10.0, 30.0001, 1.25)
            if 4.0 * a * f <= MAX_SPEED_DEG_S + 1e-9
        ]
        f_hz, a_deg = np.array(grid).T
        v = np.array([speeds(f, a) for f, a in grid])
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(path, f_hz=f_hz, a_deg=a_deg, speed=v)
    i = int(np.argmax(v))
    return float(f_hz[i]), float(a_deg[i]), float(v[i])


def trials_to_target(
    speeds: Speeds, space: SearchSpace, target: float, arm: str, seed: int, budget: int
) -> tuple[int, float]:
    """(1-based trial first >= target or budget + 1, the best speed found in the budget)."""
    prop = Proposer(space, acquisition=arm, seed=seed)
    hist: list[Observation] = []
    warm = None
    reached, top = budget + 1, -math.inf
    for i in range(1, budget + 1):
        p = prop.propose(hist, warm)
        warm = p.hyperparameters or warm
        v = speeds(p.setting.frequency_hz, p.setting.amplitude_deg)
        if v >= target and reached > budget:
            reached = i
        top = max(top, v)
        hist.append(Observation(p.setting.frequency_hz, p.setting.amplitude_deg, v))
    return reached, top


def run(seeds: int, budget: int) -> None:
    speeds, space = Speeds(), robot_space()
    f_best, a_best, best = best_speed(speeds)
    target = (1.0 - TOLERANCE) * best
    print(f"  the twin's best: {100 * best:.3f} cm/s at {f_best:.1f} Hz, {a_best:.1f} deg")
    runs: dict[str, list[int]] = {arm: [] for arm in ARMS}
    found: dict[str, list[float]] = {arm: [] for arm in ARMS}
    for seed in range(seeds):
        t0 = time.perf_counter()
        line = []
        for arm in ARMS:
            n, top = trials_to_target(speeds, space, target, arm, seed, budget)
            runs[arm].append(n)
            found[arm].append(top / best)
            line.append(f"{arm} {n} ({100 * top / best:.1f} %)")
        print(f"  seed {seed}: {'; '.join(line)} ({time.perf_counter() - t0:.0f} s)")
    rows = []
    for arm in ARMS:
        med = float(np.median(runs[arm]))
        shown = f">{budget}" if med > budget else f"{med:g}"
        within = sum(n <= budget for n in runs[arm])
        rows.append(
            [
                arm,
                shown,
                f"{within}/{seeds}",
                f"{100 * float(np.median(found[arm])):.1f} %",
                " ".join(map(str, runs[arm])),
            ]
        )
    print_table(
        f"Trials to within {TOLERANCE:.0%} of the robot twin's best speed "
        f"({100 * best:.2f} cm/s), median of {seeds} seeds, budget {budget}",
        ["arm", "median trials", "reached", "median best found / twin's best", "per seed"],
        rows,
    )


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--budget", type=int, default=20)
    args = ap.parse_args(argv)
    run(args.seeds, args.budget)


if __name__ == "__main__":
    main()
