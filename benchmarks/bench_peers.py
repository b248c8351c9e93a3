"""The project's optimiser against its peers (random search, Optuna, Ax) on the same problems.

``python -m benchmarks.bench_peers [--seeds 10] [--budget 30] [--landscapes NAME ...]
[--only single|batch|multi] [--methods NAME ...]``

Landscapes (maximised): the twin's noise-free TWI, tip deflection and thrust over the paper's
space (f/f0 0.1..1.5, A 5..30 deg, servo speed <= 480 deg/s) for both presets, Dragon Skin
and Ecoflex, each evaluated once on a 16 x 6 grid, cached in benchmarks/output/ and
interpolated with a cubic spline (as benchmarks/bench_optimiser.py does for TWI), and the
negated Branin function rescaled to the box. Every method searches the same feasible set: the
peers propose a point of the unit square, mapped onto the feasible settings by the project's
own box map (``orchestrator.optimiser.space.from_box``), so no method ever proposes a setting
the rig refuses.

Single objective (``single``: one rig; ``batch``: three rigs, three pending points per
batch): for each method, the median over seeds of the trials until one comes within 2 % and
5 % of the landscape's best (``budget + 1``, shown ``>budget``, when never), the median
simple regret (best minus best found, relative to the landscape's range) after 10, 20 and 30
trials, and the median seconds per proposal. Methods: ``ei_plus`` (the project's default),
``random`` (the project's seeded random phase), Optuna's TPE and GPSampler (optuna 5.1) and
Ax (ax-platform 1.3.1, its default generation strategy). In a batch, the project proposes
three pending-aware points (each proposal sees the other two pending), Ax asks for a batch of
three and Optuna asks three times before telling (TPE with ``constant_liar``).

Two objectives (``multi``): TWI and thrust of each preset; the hypervolume of the trials
found so far as a fraction of the true front's (the front of a dense 60 x 30 grid of the
interpolated landscapes, both objectives normalised by the front's ranges, reference point
-0.1 in each) after 10, 20 and 30 trials, median over seeds: the project's ``qlognehvi``,
Optuna's TPE, NSGA-II and GPSampler, and random.

scikit-optimize 0.10 is installed but does not import with scikit-learn 1.9.1, so it is not
a peer here. The peers are imported inside the functions that run them (the benchmark module
imports in CI, where they are not installed: ``pip install .[bench]``).
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from benchmarks._table import print_table
from benchmarks.bench_optimiser import OUTPUT, branin, paper_space
from orchestrator.optimiser import Observation, Proposer, SearchSpace, Setting
from orchestrator.optimiser.space import from_box

Landscape = Callable[[float, float], float]
METRICS = ("twi", "tip_deflection", "thrust_mean")
SINGLE_METHODS = ("ei_plus", "random", "optuna_tpe", "optuna_gp", "ax")
MULTI_METHODS = ("qlognehvi", "random", "optuna_tpe", "optuna_nsga2", "optuna_gp")
CHECKPOINTS = (10, 20, 30)


# ----------------------------------------------------------------------------- landscapes


def twin_grids(material: str, n_f: int = 16, n_a: int = 6) -> dict[str, NDArray[np.float64]]:
    """The twin's noise-free metrics on the paper's grid (cached: a twin run costs ~1 s)."""
    from benchmarks.bench_optimiser import F0_HZ, _twin_key
    from drivers.sim.twin import Twin

    path = OUTPUT / f"twin_metrics_{material}_{_twin_key()}_{n_f}x{n_a}.npz"
    if path.exists():
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    twin = Twin.from_preset(material)
    f_hz = np.linspace(0.1, 1.5, n_f) * F0_HZ
    a_deg = np.linspace(5, 30, n_a)
    rows = [[twin.true_metrics(f, math.radians(a)) for a in a_deg] for f in f_hz]
    out = {"f_hz": f_hz, "a_deg": a_deg}
    for key in METRICS:
        out[key] = np.array([[r[key] for r in row] for row in rows])
    OUTPUT.mkdir(parents=True, exist_ok=True)
    np.savez(path, **out)  # type: ignore[arg-type]
    return out


def twin_metric(material: str, key: str) -> Landscape:
    from scipy.interpolate import RegularGridInterpolator

    g = twin_grids(material)
    interp = RegularGridInterpolator((g["f_hz"], g["a_deg"]), g[key], method="cubic")
    return lambda f, a: float(interp([[f, a]])[0])


def landscapes(space: SearchSpace) -> dict[str, Landscape]:
    out = {f"{m}:{k}": twin_metric(m, k) for m in ("dragonskin", "ecoflex") for k in METRICS}
    out["branin"] = branin(space)
    return out


def dense(space: SearchSpace, fn: Landscape, n: int = 121) -> NDArray[np.float64]:
    """``fn`` at an ``n x n`` grid of the unit square mapped onto the feasible set."""
    u = np.stack(np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n)), -1).reshape(-1, 2)
    x = from_box(space, u)
    return np.array([fn(float(f), float(a)) for f, a in x])


# ----------------------------------------------------------------------------- methods


def _project(space: SearchSpace, acquisition: str, seed: int) -> Proposer:
    return Proposer(space, acquisition=acquisition, seed=seed)


def run_project(
    space: SearchSpace, fn: Landscape, acquisition: str, seed: int, budget: int, batch: int
) -> tuple[list[float], float]:
    """The project's proposer (``batch`` pending-aware proposals per round)."""
    prop = _project(space, acquisition, seed)
    history: list[Observation] = []
    values: list[float] = []
    warm = None
    spent = 0.0
    while len(values) < budget:
        pending: list[Setting] = []
        for _ in range(min(batch, budget - len(values))):
            t0 = time.perf_counter()
            p = prop.propose(history, warm, pending)
            spent += time.perf_counter() - t0
            warm = p.hyperparameters or warm
            pending.append(p.setting)
        for s in pending:
            v = fn(s.frequency_hz, s.amplitude_deg)
            history.append(Observation(s.frequency_hz, s.amplitude_deg, v))
            values.append(v)
    return values, spent / budget


def _optuna_sampler(name: str, seed: int, batch: int, n_objectives: int = 1):  # type: ignore[no-untyped-def]
    import optuna

    if name == "optuna_tpe":
        return optuna.samplers.TPESampler(seed=seed, constant_liar=batch > 1)
    if name == "optuna_gp":
        return optuna.samplers.GPSampler(seed=seed)
    if name == "optuna_nsga2":
        return optuna.samplers.NSGAIISampler(seed=seed, population_size=10)
    return optuna.samplers.RandomSampler(seed=seed)


def run_optuna(
    space: SearchSpace,
    fns: Sequence[Landscape],
    name: str,
    seed: int,
    budget: int,
    batch: int = 1,
) -> tuple[list[list[float]], float]:
    """Optuna ask/tell over the unit square (``batch`` asks before the tells)."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(
        directions=["maximize"] * len(fns), sampler=_optuna_sampler(name, seed, batch, len(fns))
    )
    values: list[list[float]] = []
    spent = 0.0
    while len(values) < budget:
        asked = []
        for _ in range(min(batch, budget - len(values))):
            t0 = time.perf_counter()
            trial = study.ask()
            u = [trial.suggest_float("u0", 0.0, 1.0), trial.suggest_float("u1", 0.0, 1.0)]
            spent += time.perf_counter() - t0
            asked.append((trial, u))
        for trial, u in asked:
            f, a = from_box(space, np.array([u]))[0]
            v = [fn(float(f), float(a)) for fn in fns]
            study.tell(trial, v if len(v) > 1 else v[0])
            values.append(v)
    return values, spent / budget


def run_ax(
    space: SearchSpace, fn: Landscape, seed: int, budget: int, batch: int = 1
) -> tuple[list[float], float]:
    """Ax's Client (default generation strategy) over the unit square, batches of ``batch``."""
    import logging

    from ax import Client, RangeParameterConfig

    logging.getLogger("ax").setLevel(logging.ERROR)
    client = Client(random_seed=seed)
    client.configure_experiment(
        parameters=[
            RangeParameterConfig(name=n, parameter_type="float", bounds=(0.0, 1.0))
            for n in ("u0", "u1")
        ]
    )
    client.configure_optimization(objective="y")
    values: list[float] = []
    spent = 0.0
    while len(values) < budget:
        t0 = time.perf_counter()
        trials = client.get_next_trials(max_trials=min(batch, budget - len(values)))
        spent += time.perf_counter() - t0
        for index, params in trials.items():
            f, a = from_box(space, np.array([[params["u0"], params["u1"]]]))[0]
            v = fn(float(f), float(a))
            client.complete_trial(index, raw_data={"y": v})
            values.append(v)
    return values, spent / budget


def run_single(
    space: SearchSpace, fn: Landscape, method: str, seed: int, budget: int, batch: int
) -> tuple[list[float], float]:
    if method in ("ei_plus", "random"):
        return run_project(space, fn, method, seed, budget, batch)
    if method == "ax":
        return run_ax(space, fn, seed, budget, batch)
    vals, spent = run_optuna(space, [fn], method, seed, budget, batch)
    return [v[0] for v in vals], spent


def run_multi(
    space: SearchSpace, fns: Sequence[Landscape], method: str, seed: int, budget: int
) -> list[list[float]]:
    """Two objectives: the project's ``qlognehvi`` or random, or an Optuna sampler."""
    if method not in ("qlognehvi", "random"):
        return run_optuna(space, fns, method, seed, budget)[0]
    from orchestrator.optimiser.outcome_proposer import OutcomeProposer, OutcomeSpec

    prop = OutcomeProposer(space, OutcomeSpec((True,) * len(fns)), method, seed=seed)
    history: list[Observation] = []
    values: list[list[float]] = []
    warm = None
    while len(values) < budget:
        p = prop.propose(history, warm)
        warm = p.hyperparameters or warm
        s = p.setting
        v = [fn(s.frequency_hz, s.amplitude_deg) for fn in fns]
        history.append(Observation(s.frequency_hz, s.amplitude_deg, v[0], outcomes=tuple(v)))
        values.append(v)
    return values


# ----------------------------------------------------------------------------- measures


def trials_to(values: Sequence[float], best: float, span: float, tol: float) -> int:
    """The first trial (1-based) within ``tol`` of ``best`` (relative to ``|best|``, or to
    the range for a best near zero); ``len + 1`` when none."""
    scale = abs(best) if abs(best) > 1e-9 * span else span
    for i, v in enumerate(values, 1):
        if v >= best - tol * scale:
            return i
    return len(values) + 1


def regret(values: Sequence[float], best: float, span: float, n: int) -> float:
    return (best - max(values[:n])) / span


def pareto_2d(y: NDArray[np.float64]) -> NDArray[np.float64]:
    order = np.argsort(-y[:, 0], kind="stable")
    front, top = [], -math.inf
    for i in order:
        if y[i, 1] > top:
            front.append(y[i])
            top = y[i, 1]
    return np.array(front)


def hypervolume(y: NDArray[np.float64], ref: NDArray[np.float64]) -> float:
    """The 2-D dominated area above ``ref`` (BoTorch's DominatedPartitioning)."""
    import torch
    from botorch.utils.multi_objective.box_decompositions.dominated import (
        DominatedPartitioning,
    )

    part = DominatedPartitioning(ref_point=torch.as_tensor(ref), Y=torch.as_tensor(y))
    return float(part.compute_hypervolume())


# ----------------------------------------------------------------------------- tables


def _median(xs: Sequence[float]) -> float:
    return float(np.median(np.asarray(xs, dtype=np.float64)))


def _shown_trials(x: float, budget: int) -> str:
    return f">{budget}" if x > budget else f"{x:g}"


def single_table(
    names: Sequence[str], methods: Sequence[str], seeds: int, budget: int, batch: int
) -> None:
    space = paper_space()
    lands = landscapes(space)
    rows = []
    for name in names:
        fn = lands[name]
        grid = dense(space, fn)
        best, span = float(grid.max()), float(np.ptp(grid))
        for method in methods:
            to2, to5, spent = [], [], []
            reg: dict[int, list[float]] = {n: [] for n in CHECKPOINTS}
            for seed in range(seeds):
                vals, sec = run_single(space, fn, method, seed, budget, batch)
                best_run = max(best, max(vals))  # the spline may peak between grid points
                to2.append(trials_to(vals, best_run, span, 0.02))
                to5.append(trials_to(vals, best_run, span, 0.05))
                for n in CHECKPOINTS:
                    if n <= budget:
                        reg[n].append(regret(vals, best_run, span, n))
                spent.append(sec)
            rows.append(
                [
                    name,
                    method,
                    _shown_trials(_median(to2), budget),
                    _shown_trials(_median(to5), budget),
                    *(f"{_median(reg[n]):.4f}" if reg[n] else "-" for n in CHECKPOINTS),
                    f"{_median(spent):.3f}",
                ]
            )
            print(rows[-1], flush=True)
    rigs = "one rig" if batch == 1 else f"{batch} rigs (batches of {batch})"
    print_table(
        f"Single objective, {rigs}: median over {seeds} seeds, budget {budget}",
        [
            "landscape",
            "method",
            "to 2 %",
            "to 5 %",
            *(f"regret@{n}" for n in CHECKPOINTS),
            "s/proposal",
        ],
        rows,
    )


def multi_table(materials: Sequence[str], methods: Sequence[str], seeds: int, budget: int) -> None:
    space = paper_space()
    rows = []
    for material in materials:
        fns = [twin_metric(material, "twi"), twin_metric(material, "thrust_mean")]
        y = np.stack([dense(space, fn, 61) for fn in fns], -1)
        front = pareto_2d(y)
        lo, span = front.min(axis=0), np.ptp(front, axis=0)
        ref = np.array([-0.1, -0.1])
        true_hv = hypervolume((front - lo) / span, ref)
        for method in methods:
            ratios: dict[int, list[float]] = {n: [] for n in CHECKPOINTS}
            for seed in range(seeds):
                vals = (np.array(run_multi(space, fns, method, seed, budget)) - lo) / span
                for n in CHECKPOINTS:
                    if n <= budget:
                        ratios[n].append(hypervolume(vals[:n], ref) / true_hv)
            rows.append(
                [
                    f"{material}:twi+thrust",
                    method,
                    *(f"{_median(ratios[n]):.3f}" if ratios[n] else "-" for n in CHECKPOINTS),
                ]
            )
            print(rows[-1], flush=True)
    print_table(
        f"Two objectives: hypervolume / true front's, median over {seeds} seeds",
        ["problem", "method", *(f"HV@{n}" for n in CHECKPOINTS)],
        rows,
    )


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--budget", type=int, default=30)
    ap.add_argument("--only", choices=("single", "batch", "multi"), action="append")
    ap.add_argument("--landscapes", nargs="+", default=None)
    ap.add_argument("--methods", nargs="+", default=None)
    ap.add_argument("--materials", nargs="+", default=["dragonskin", "ecoflex"])
    args = ap.parse_args(argv)
    names = args.landscapes or [
        *(f"{m}:{k}" for m in ("dragonskin", "ecoflex") for k in METRICS),
        "branin",
    ]
    parts = args.only or ["single", "batch", "multi"]
    if "single" in parts:
        single_table(names, args.methods or SINGLE_METHODS, args.seeds, args.budget, 1)
    if "batch" in parts:
        single_table(names, args.methods or SINGLE_METHODS, args.seeds, args.budget, 3)
    if "multi" in parts:
        multi_table(args.materials, args.methods or MULTI_METHODS, args.seeds, args.budget)


if __name__ == "__main__":
    main()
