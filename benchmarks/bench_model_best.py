"""The best by the model against the best observed trial, on the twin's noisy landscapes.

``python -m benchmarks.bench_model_best [--seeds 10] [--noise 0.05] [--marks 10,20,30]
[--only twi|thrust_mean]``

Each run is an ei_plus campaign (the proposer warm-started as the runner does, seed = the
run's seed) on the Dragon Skin twin's true TWI or mean thrust over the paper's space (f/f0
0.1..1.5 with f0 = 3.2 Hz, A 5..30 deg, servo speed <= 480 deg/s), each measurement the true
value plus Gaussian noise of ``--noise`` times the landscape's range over the feasible set.
The true landscapes are ``Twin.true_metrics`` on a 16 x 6 grid (cached in
benchmarks/output/ under a hash of the twin's code), interpolated with a cubic spline; the
twin's true best is the best of a dense 201 x 201 sweep of the feasible set (its boundary
on the speed limit included).

After 10, 20 and 30 trials, two answers to "which setting is best":

- best observed: the trial with the largest measured value (``results best``);
- best by the model: ``orchestrator.optimiser.model_best`` (``results best --model``), the GP
  the next proposal would fit, its posterior mean maximised over the feasible set.

Each answer's distance to the twin's true best: the shortfall of the *true* value at the
chosen setting (in the metric's unit) and the distance of the setting from the true
maximiser in the unit square of the space. The table gives the medians over seeds and the
seeds where the model's setting is truly better, worse or as good (better / worse / tie).
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from benchmarks._table import print_table
from benchmarks.bench_optimiser import F0_HZ, _twin_key, paper_space
from orchestrator.optimiser import Observation, Proposer, SearchSpace

OUTPUT = Path(__file__).resolve().parent / "output"
METRICS = {"twi": "TWI", "thrust_mean": "thrust (N)"}
Landscape = Callable[[float, float], float]


def twin_grids(n_f: int = 16, n_a: int = 6) -> tuple[NDArray, NDArray, dict[str, NDArray]]:
    """The twin's true TWI and mean thrust on a grid (cached: a twin run costs a second)."""
    from drivers.sim.twin import Twin

    path = OUTPUT / f"twin_twi_thrust_{_twin_key()}_{n_f}x{n_a}.npz"
    if path.exists():
        with np.load(path, allow_pickle=False) as z:
            return z["f_hz"], z["a_deg"], {k: z[k] for k in METRICS}
    f_hz = np.linspace(0.1, 1.5, n_f) * F0_HZ
    a_deg = np.linspace(5, 30, n_a)
    twin = Twin.from_preset("dragonskin")
    rows = [[twin.true_metrics(f, math.radians(a)) for a in a_deg] for f in f_hz]
    values = {k: np.array([[m[k] for m in row] for row in rows]) for k in METRICS}
    OUTPUT.mkdir(parents=True, exist_ok=True)
    np.savez(path, f_hz=f_hz, a_deg=a_deg, **values)
    return f_hz, a_deg, values


def landscapes() -> dict[str, Landscape]:
    from scipy.interpolate import RegularGridInterpolator

    f_hz, a_deg, values = twin_grids()
    out: dict[str, Landscape] = {}
    for key, grid in values.items():
        interp = RegularGridInterpolator((f_hz, a_deg), grid, method="cubic")
        out[key] = lambda f, a, i=interp: float(i([[f, a]])[0])
    return out


def true_best(space: SearchSpace, fn: Landscape) -> tuple[NDArray, float, float]:
    """(maximiser in the unit square, best value, range) over a dense feasible sweep: a
    201 x 201 grid of the unit square mapped onto the feasible set (``from_box``), so the
    speed limit's curve, where the thrust peaks, is swept too."""
    from orchestrator.optimiser.space import from_box

    z = np.linspace(0.0, 1.0, 201)
    grid = from_box(space, np.stack(np.meshgrid(z, z), axis=-1).reshape(-1, 2))
    values = np.array([fn(f, a) for f, a in grid])
    i = int(np.argmax(values))
    return space.to_unit(grid[i]), float(values[i]), float(np.ptp(values))


def run(
    space: SearchSpace, fn: Landscape, sd: float, seed: int, marks: tuple[int, ...]
) -> dict[int, tuple[tuple[float, float], tuple[float, float]]]:
    """One campaign: per mark, the (observed, model) settings as (f, A)."""
    from orchestrator.optimiser.model_best import model_best

    rng = np.random.default_rng([seed, 7])
    proposer = Proposer(space, acquisition="ei_plus", seed=seed)
    hist: list[Observation] = []
    warm = None
    out = {}
    for n in range(1, max(marks) + 1):
        p = proposer.propose(hist, warm)
        warm = p.hyperparameters or warm
        f, a = p.setting.frequency_hz, p.setting.amplitude_deg
        hist.append(Observation(f, a, fn(f, a) + float(rng.normal(0.0, sd))))
        if n in marks:
            best = model_best(proposer, hist, warm)
            top = hist[best.measured_index]
            s = best.model.setting
            out[n] = ((top.frequency_hz, top.amplitude_deg), (s.frequency_hz, s.amplitude_deg))
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--noise", type=float, default=0.05, help="noise sd / landscape range")
    ap.add_argument("--marks", default="10,20,30")
    ap.add_argument("--only", choices=sorted(METRICS), help="one landscape")
    args = ap.parse_args(argv)
    marks = tuple(int(m) for m in args.marks.split(","))
    space = paper_space()
    rows = []
    t0 = time.perf_counter()
    for key, fn in landscapes().items():
        if args.only and key != args.only:
            continue
        u_best, v_best, span = true_best(space, fn)
        sd = args.noise * span
        # shortfall[mark] = [(observed, model) per seed]; likewise the setting distance
        short: dict[int, list[tuple[float, float]]] = {m: [] for m in marks}
        dist: dict[int, list[tuple[float, float]]] = {m: [] for m in marks}
        for seed in range(args.seeds):
            for n, picks in run(space, fn, sd, seed, marks).items():
                short[n].append(tuple(v_best - fn(*s) for s in picks))  # type: ignore[arg-type]
                dist[n].append(
                    tuple(float(np.linalg.norm(space.to_unit(s) - u_best)) for s in picks)  # type: ignore[arg-type]
                )
                print(
                    f"  {key} seed {seed} n {n}: shortfall observed {short[n][-1][0]:.4g} "
                    f"model {short[n][-1][1]:.4g}; distance observed {dist[n][-1][0]:.3g} "
                    f"model {dist[n][-1][1]:.3g} ({time.perf_counter() - t0:.0f} s)",
                    flush=True,
                )
        for n in marks:
            s_obs, s_mod = np.array(short[n]).T
            d_obs, d_mod = np.array(dist[n]).T
            rows.append(
                [
                    METRICS[key],
                    f"{v_best:.4g}",
                    f"{sd:.3g}",
                    n,
                    f"{np.median(s_obs):.3g}",
                    f"{np.median(s_mod):.3g}",
                    f"{np.median(d_obs):.3g}",
                    f"{np.median(d_mod):.3g}",
                    f"{np.sum(s_mod < s_obs - 1e-9)} / {np.sum(s_mod > s_obs + 1e-9)} / "
                    f"{np.sum(np.abs(s_mod - s_obs) <= 1e-9)}",
                ]
            )
    print_table(
        f"Distance to the twin's true best, median of {args.seeds} seeds (ei_plus, noise sd "
        f"{args.noise:g} x the landscape's range; {time.perf_counter() - t0:.0f} s)",
        [
            "landscape",
            "true best",
            "noise sd",
            "trials",
            "shortfall obs.",
            "shortfall model",
            "dist. obs.",
            "dist. model",
            "model better / worse / tie",
        ],
        rows,
    )


if __name__ == "__main__":
    main()
