"""Optimiser benchmarks: proposal time against history size, and sample efficiency.

``python -m benchmarks.bench_optimiser [--seeds 20] [--budget 40] [--only time|efficiency]``

Proposal time: one cold proposal, then the best of three warm-started ones (the campaign's
steady state), at n = 10 ... 3,000 observations of a noisy 2-D landscape spread over the
space; and, best of five, at n = 50 ... 200 on a campaign's own history in the shipped
campaigns' mixed space (trials proposed by ei_plus itself, piled up at the optimum), where
expected-improvement-plus retries up to five times, each retry a further search: what the
campaign loop pays.

Sample efficiency: the median over seeds of the number of trials until one comes within 2 %
of the best value, for each acquisition, on (1) the twin's noise-free TWI landscape over the
paper's space (f/f0 0.1..1.5 with f0 = 3.2 Hz, A 5..30 deg, servo speed <= 480 deg/s = 80 RPM),
evaluated once on a grid, cached in benchmarks/output/ and interpolated with a cubic spline;
(2) Branin and (3) the six-hump camel over their usual domains, negated for maximisation, with
their known optima as the best values. "Within 2 %" is ``value >= best - 0.02 * |best|``
(Branin: <= 0.4059; camel: <= -1.0110 before negation). A run that never gets there within
the budget counts as ``budget + 1`` (shown as ``>budget``).
"""

from __future__ import annotations

import argparse
import hashlib
import inspect
import math
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from benchmarks._table import print_table
from orchestrator.optimiser import Observation, Proposer, SearchSpace, Setting, grid_design

OUTPUT = Path(__file__).resolve().parent / "output"
F0_HZ = 3.2
MAX_SPEED_DEG_S = 480.0
TOLERANCE = 0.02
ACQUISITIONS = ("ei_plus", "log_ei", "ucb", "random", "grid")

Landscape = Callable[[float, float], float]


def paper_space(max_speed: float | None = MAX_SPEED_DEG_S) -> SearchSpace:
    return SearchSpace.from_config(
        frequency={"min": 0.1, "max": 1.5, "unit": "ratio"},
        amplitude={"min": 5, "max": 30},
        f0_hz=F0_HZ,
        max_speed_deg_s=max_speed,
    )


# ----------------------------------------------------------------------------- landscapes


def _unit(space: SearchSpace, f: float, a: float) -> tuple[float, float]:
    u = space.to_unit([f, a])
    return float(u[0]), float(u[1])


# Known optima of the standard test functions (their minima; we maximise the negation).
BRANIN_MIN = 0.397887  # at (-pi, 12.275), (pi, 2.275), (9.42478, 2.475)
CAMEL_MIN = -1.0316284535  # at (0.0898, -0.7126) and (-0.0898, 0.7126)


def branin(space: SearchSpace) -> Landscape:
    """Negated Branin, x1 in [-5, 10] along frequency and x2 in [0, 15] along amplitude."""
    b, c, t = 5.1 / (4 * math.pi**2), 5 / math.pi, 1 / (8 * math.pi)

    def fn(f: float, a: float) -> float:
        u1, u2 = _unit(space, f, a)
        x1, x2 = -5 + 15 * u1, 15 * u2
        return -((x2 - b * x1**2 + c * x1 - 6) ** 2 + 10 * (1 - t) * math.cos(x1) + 10)

    return fn


def camel(space: SearchSpace) -> Landscape:
    """Negated six-hump camel, x in [-2, 2] along frequency and y in [-1, 1] along amplitude."""

    def fn(f: float, a: float) -> float:
        u1, u2 = _unit(space, f, a)
        x, y = -2 + 4 * u1, -1 + 2 * u2
        return -((4 - 2.1 * x**2 + x**4 / 3) * x**2 + x * y + (-4 + 4 * y**2) * y**2)

    return fn


def _twin_key() -> str:
    """Changes whenever the twin's code, presets or the metric definitions change."""
    import drivers.sim.physics
    import drivers.sim.presets
    import drivers.sim.twin
    import estimators.fields
    import estimators.metrics

    h = hashlib.sha256()
    mods = (drivers.sim.twin, drivers.sim.physics, drivers.sim.presets, estimators.metrics)
    for mod in (*mods, estimators.fields):
        h.update(inspect.getsource(mod).encode())
    return h.hexdigest()[:16]


def twin_grid(n_f: int = 16, n_a: int = 6) -> tuple[NDArray, NDArray, NDArray]:
    """TWI of the Dragon Skin twin on a grid (cached: a twin run costs about a second)."""
    from drivers.sim.twin import Twin

    path = OUTPUT / f"twin_twi_{_twin_key()}_{n_f}x{n_a}.npz"
    if path.exists():
        with np.load(path, allow_pickle=False) as z:
            return z["f_hz"], z["a_deg"], z["twi"]
    f_hz = np.linspace(0.1, 1.5, n_f) * F0_HZ
    a_deg = np.linspace(5, 30, n_a)
    twin = Twin.from_preset("dragonskin")
    twi = np.array([[twin.true_metrics(f, math.radians(a))["twi"] for a in a_deg] for f in f_hz])
    OUTPUT.mkdir(parents=True, exist_ok=True)
    np.savez(path, f_hz=f_hz, a_deg=a_deg, twi=twi)
    return f_hz, a_deg, twi


def twin_landscape() -> Landscape:
    from scipy.interpolate import RegularGridInterpolator

    f_hz, a_deg, twi = twin_grid()
    interp = RegularGridInterpolator((f_hz, a_deg), twi, method="cubic")
    return lambda f, a: float(interp([[f, a]])[0])


def best_value(space: SearchSpace, fn: Landscape, n: int = 201) -> float:
    grid = space.dense_grid(n)
    grid = grid[space.feasible(grid)]
    return max(fn(f, a) for f, a in grid)


# ----------------------------------------------------------------------------- runs


def trials_to_target(
    space: SearchSpace, fn: Landscape, target: float, acquisition: str, seed: int, budget: int
) -> int:
    """1-based index of the first trial with value >= target (budget + 1 if none)."""
    grid = grid_design(space, 8, 4) if acquisition == "grid" else None
    prop = Proposer(space, acquisition=acquisition, seed=seed, grid=grid)
    hist: list[Observation] = []
    warm = None
    from orchestrator.optimiser import SearchExhausted

    for i in range(1, budget + 1):
        try:
            p = prop.propose(hist, warm)
        except SearchExhausted:
            return budget + 1
        warm = p.hyperparameters or warm
        s: Setting = p.setting
        v = fn(s.frequency_hz, s.amplitude_deg)
        if v >= target:
            return i
        hist.append(Observation(s.frequency_hz, s.amplitude_deg, v))
    return budget + 1


def efficiency(seeds: int, budget: int) -> None:
    unbounded = paper_space(max_speed=None)
    twin_space = paper_space()
    twin = twin_landscape()
    cases: list[tuple[str, SearchSpace, Landscape, float]] = [
        ("twin TWI (Dragon Skin)", twin_space, twin, best_value(twin_space, twin)),
        ("Branin", unbounded, branin(unbounded), -BRANIN_MIN),
        ("six-hump camel", unbounded, camel(unbounded), -CAMEL_MIN),
    ]
    rows = []
    for name, space, fn, best in cases:
        target = best - TOLERANCE * abs(best)
        row: list[object] = [name, f"{best:.4g}"]
        for acquisition in ACQUISITIONS:
            t0 = time.perf_counter()
            runs = [
                trials_to_target(space, fn, target, acquisition, seed, budget)
                for seed in (range(seeds) if acquisition != "grid" else [0])
            ]
            med = float(np.median(runs))
            row.append(f">{budget}" if med > budget else f"{med:g}")
            print(
                f"  {name}: {acquisition} runs {runs} ({time.perf_counter() - t0:.0f} s)",
                flush=True,
            )
        rows.append(row)
    print_table(
        f"Trials to come within {TOLERANCE:.0%} of the best value (median of {seeds} seeds; "
        f"grid is one fixed 8 x 4 sweep)",
        ["landscape", "best", *ACQUISITIONS],
        rows,
    )


def proposal_time(sizes: tuple[int, ...] = (10, 50, 200, 1000, 3000)) -> None:
    space = paper_space()
    fn = camel(paper_space(max_speed=None))
    rng = np.random.default_rng(0)
    rows = []
    for n in sizes:
        pts = []
        while len(pts) < n:
            cand = np.column_stack([rng.uniform(0.32, 4.8, 4 * n), rng.uniform(5, 30, 4 * n)])
            pts.extend(cand[space.feasible(cand)].tolist())
        x = np.array(pts[:n])
        hist = [Observation(f, a, fn(f, a) + rng.normal(0, 0.01)) for f, a in x]
        prop = Proposer(space, seed=0)
        t0 = time.perf_counter()
        cold = prop.propose(hist)
        cold_s = time.perf_counter() - t0
        warm_times, fit, gen, retries = [], [], [], []
        for _ in range(3):
            t0 = time.perf_counter()
            p = prop.propose(hist, cold.hyperparameters)
            warm_times.append(time.perf_counter() - t0)
            fit.append(p.fit_seconds)
            gen.append(p.generation_seconds)
            retries.append(p.overexploit_retries)
        i = int(np.argmin(warm_times))
        goal = 0.3 if n <= 200 else (1.0 if n <= 1000 else 15.0)
        rows.append(
            [n, cold_s, warm_times[i], fit[i], gen[i], retries[i], goal, warm_times[i] <= goal]
        )
    print_table(
        "Proposal time (s), ei_plus, paper space with speed limit",
        [
            "n",
            "cold",
            "warm (best of 3)",
            "warm fit",
            "warm generation",
            "EI+ retries",
            "goal",
            "met",
        ],
        rows,
    )


def campaign_space() -> SearchSpace:
    """The shipped campaigns' space: f/f0 0.1..1.5 continuous by A in {10, 20, 30} deg."""
    return SearchSpace.from_config(
        frequency={"min": 0.1, "max": 1.5, "unit": "ratio"},
        amplitude={"values": [10, 20, 30]},
        f0_hz=F0_HZ,
        max_speed_deg_s=720.0,
    )


def campaign_history(space: SearchSpace, n: int, seed: int = 0) -> list[Observation]:
    """The history a campaign builds: ``n`` trials proposed by ei_plus itself (warm-started,
    as the runner does) on the negated six-hump camel with noise of sd 0.01. Late in such a
    run the trials pile up at the optimum, expected-improvement-plus finds the best point
    over-exploiting and retries (up to five times: six searches a proposal)."""
    fn = camel(paper_space(max_speed=None))
    rng = np.random.default_rng(seed)
    prop = Proposer(space, seed=seed)
    hist: list[Observation] = []
    warm = None
    for _ in range(n):
        p = prop.propose(hist, warm)
        warm = p.hyperparameters
        f, a = p.setting.frequency_hz, p.setting.amplitude_deg
        hist.append(Observation(f, a, fn(f, a) + float(rng.normal(0, 0.01))))
    return hist


def proposal_time_converged(sizes: tuple[int, ...] = (50, 100, 150, 200)) -> None:
    """What a campaign's loop pays per proposal late in a run (bench_campaign's case)."""
    space = campaign_space()
    full = campaign_history(space, max(sizes))
    rows = []
    for n in sizes:
        hist = full[:n]
        prop = Proposer(space, seed=0)
        warm = prop.propose(hist).hyperparameters
        best = None
        for _ in range(5):
            t0 = time.perf_counter()
            p = prop.propose(hist, warm)
            t = time.perf_counter() - t0
            if best is None or t < best[0]:
                best = (t, p)
        assert best is not None
        t, p = best
        rows.append(
            [n, t, p.fit_seconds, p.generation_seconds, p.overexploit_retries, 0.3, t <= 0.3]
        )
    print_table(
        "Proposal time (s), ei_plus, a campaign's own history, f x {10, 20, 30} deg "
        "(best of 5, warm-started)",
        ["n", "warm", "fit", "generation", "EI+ retries", "goal", "met"],
        rows,
    )


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--budget", type=int, default=40)
    ap.add_argument("--only", choices=("time", "efficiency"), default=None)
    args = ap.parse_args(argv if argv is not None else [])
    if args.only in (None, "time"):
        proposal_time()
        proposal_time_converged()
    if args.only in (None, "efficiency"):
        efficiency(args.seeds, args.budget)


if __name__ == "__main__":
    import sys

    main(sys.argv[1:])
