"""The project's optimiser against its peers (random search, Optuna, Ax) on the same problems.

``python -m benchmarks.bench_peers [--seeds 10] [--budget 30] [--landscapes NAME ...]
[--only single|batch|multi] [--methods NAME ...] [--materials NAME ...] [--jobs N]
[--record FILE] [--markdown]``

``--jobs N`` runs N runs at a time, each in a worker process of its own on one core
(benchmarks/_workers.py: tasks and results as JSON lines); ``--record FILE`` appends each
finished run to FILE and reuses the runs already there, so a run that was stopped goes on
where it stopped and the tables can be printed again without rerunning (``--markdown``:
as docs/optimiser.md has them).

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
trials, the late trials' quality (the mean of trials 21-30 normalised by the landscape's
range, 1 = its best, median over seeds: a method refining near the optimum scores near 1, one
still exploring far lower), the share of the project's model proposals that needed the
plus rule's retry, and the median seconds per proposal (a campaign's: warm-started from the
previous proposal). Methods: ``ei_plus`` (the project's default, the paper's setting),
``log_ei`` (plain EI without the plus rule: the setting whose late trials refine),
``random`` (the project's seeded random phase), Optuna's TPE and GPSampler (optuna 5.1) and
Ax (ax-platform 1.3.1, its default generation strategy). In a batch, the project proposes
three pending-aware points (each proposal sees the other two pending), Ax asks for a batch of
three and Optuna asks three times before telling (TPE with ``constant_liar``).

Two objectives (``multi``): TWI and thrust of each preset; the hypervolume of the trials
found so far as a fraction of the true front's (the front of a dense 61 x 61 map of the
interpolated landscapes, both objectives normalised by the front's ranges, reference point
-0.1 in each) after 10, 20 and 30 trials, median over seeds: the project's ``qlognehvi``,
Optuna's TPE, NSGA-II and GPSampler, and random.

scikit-optimize 0.10 is installed but does not import with scikit-learn 1.9.1, so it is not
a peer here. The peers are imported inside the functions that run them (the benchmark module
imports in CI, where they are not installed: ``pip install .[bench]``).
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from benchmarks._table import print_table
from benchmarks._workers import run_in_workers, serve
from benchmarks.bench_optimiser import OUTPUT, branin, paper_space
from benchmarks.peer_methods import (
    PROJECT_METHODS,
    Landscape,
    RunOutcome,
    run_multi,
    run_single,
)
from orchestrator.optimiser import SearchSpace
from orchestrator.optimiser.space import from_box

METRICS = ("twi", "tip_deflection", "thrust_mean")
SINGLE_METHODS = (*PROJECT_METHODS, "optuna_tpe", "optuna_gp", "ax")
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


# ----------------------------------------------------------------------------- the runs

# One run: (part, problem, method, seed). part: "single" (one rig), "batch" (three rigs) or
# "multi" (two objectives); problem: a landscape name, or a material for "multi".
RunKey = tuple[str, str, str, int]
BATCH = {"single": 1, "batch": 3}


@functools.cache
def _problem(part: str, problem: str) -> tuple[SearchSpace, list[Landscape]]:
    space = paper_space()
    if part == "multi":
        return space, [twin_metric(problem, "twi"), twin_metric(problem, "thrust_mean")]
    return space, [landscapes(space)[problem]]


def execute(key: RunKey, budget: int) -> RunOutcome:
    """One run, in whichever process it lands."""
    part, problem, method, seed = key
    space, fns = _problem(part, problem)
    if part == "multi":
        return run_multi(space, fns, method, seed, budget)
    return run_single(space, fns[0], method, seed, budget, BATCH[part])


def _single_threaded() -> None:
    # Every method runs on one core, as the project's proposer does by design: with --jobs 2
    # on a 2-core machine, two runs never fight over each other's torch threads.
    import torch

    torch.set_num_threads(1)


def _worker_run(task: dict[str, Any]) -> dict[str, Any]:
    part, problem, method, seed = task["key"]
    return asdict(execute((part, problem, method, int(seed)), int(task["budget"])))


def _record_id(key: RunKey, budget: int) -> str:
    from benchmarks.bench_optimiser import _twin_key

    return json.dumps([*key, budget, _twin_key()])


def run_all(
    keys: Sequence[RunKey], budget: int, jobs: int, record: Path | None
) -> dict[RunKey, RunOutcome]:
    """Every run, ``jobs`` processes at a time; with ``record``, each finished run is
    appended to it as a JSON line and a run already there (same key, budget and twin) is not
    run again, so an interrupted benchmark goes on where it stopped."""
    done: dict[RunKey, RunOutcome] = {}
    ids = {_record_id(k, budget): k for k in keys}
    if record is not None and record.exists():
        for line in record.read_text().splitlines():
            entry = json.loads(line)
            if entry["id"] in ids:
                done[ids[entry["id"]]] = RunOutcome(**entry["outcome"])
    todo = [k for k in keys if k not in done]
    # The long runs first (two objectives, Ax), so the last minutes are not one long run.
    todo.sort(key=lambda k: (k[0] != "multi", k[2] != "ax"))
    print(f"{len(done)} runs recorded, {len(todo)} to run, {jobs} at a time", file=sys.stderr)
    t0 = time.perf_counter()

    def finished(key: RunKey, outcome: RunOutcome) -> None:
        done[key] = outcome
        if record is not None:
            record.parent.mkdir(parents=True, exist_ok=True)
            with record.open("a") as fh:
                line = {"id": _record_id(key, budget), "outcome": asdict(outcome)}
                fh.write(json.dumps(line) + "\n")
        n = len(done) - (len(keys) - len(todo))
        took = time.perf_counter() - t0
        print(f"[{n}/{len(todo)}] {' '.join(map(str, key))}: {took:.0f} s", file=sys.stderr)

    if jobs <= 1:
        _single_threaded()
        for key in todo:
            finished(key, execute(key, budget))
    else:
        run_in_workers(
            [{"key": list(k), "budget": budget} for k in todo],
            jobs,
            "benchmarks.bench_peers",
            lambda task, result: finished(tuple(task["key"]), RunOutcome(**result)),  # type: ignore[arg-type]
        )
    return done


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


# A table's printer: (title, columns, rows); print_table (rich) or print_markdown.
ShowTable = Callable[[str, Sequence[str], Sequence[Sequence[object]]], None]
LATE = (20, 30)  # trials 21..30: where the issue saw the plus rule's late trials wander


def single_table(
    part: str,
    names: Sequence[str],
    methods: Sequence[str],
    seeds: int,
    budget: int,
    results: dict[RunKey, RunOutcome],
    show: ShowTable = print_table,
) -> None:
    space = paper_space()
    lands = landscapes(space)
    rows = []
    for name in names:
        grid = dense(space, lands[name])
        best, lo, span = float(grid.max()), float(grid.min()), float(np.ptp(grid))
        for method in methods:
            to2, to5, spent, late = [], [], [], []
            reg: dict[int, list[float]] = {n: [] for n in CHECKPOINTS}
            model = retried = 0
            for seed in range(seeds):
                run = results[(part, name, method, seed)]
                vals = run.values
                best_run = max(best, max(vals))  # the spline may peak between grid points
                to2.append(trials_to(vals, best_run, span, 0.02))
                to5.append(trials_to(vals, best_run, span, 0.05))
                for n in CHECKPOINTS:
                    if n <= budget:
                        reg[n].append(regret(vals, best_run, span, n))
                if budget >= LATE[1]:
                    late.append(float(np.mean(vals[LATE[0] : LATE[1]]) - lo) / (best_run - lo))
                spent.append(run.seconds)
                model += run.model_proposals
                retried += run.retried
            rows.append(
                [
                    name,
                    method,
                    _shown_trials(_median(to2), budget),
                    _shown_trials(_median(to5), budget),
                    *(f"{_median(reg[n]):.4f}" if reg[n] else "-" for n in CHECKPOINTS),
                    f"{_median(late):.2f}" if late else "-",
                    f"{100 * retried / model:.0f}" if model else "-",
                    f"{_median(spent):.3f}",
                ]
            )
    rigs = "one rig" if part == "single" else f"three rigs (batches of {BATCH[part]})"
    show(
        f"Single objective, {rigs}: median over {seeds} seeds, budget {budget}",
        [
            "landscape",
            "method",
            "to 2 %",
            "to 5 %",
            *(f"regret@{n}" for n in CHECKPOINTS),
            "late 21-30",
            "retry %",
            "s/proposal",
        ],
        rows,
    )


def multi_table(
    materials: Sequence[str],
    methods: Sequence[str],
    seeds: int,
    budget: int,
    results: dict[RunKey, RunOutcome],
    show: ShowTable = print_table,
) -> None:
    space = paper_space()
    rows = []
    for material in materials:
        fns = _problem("multi", material)[1]
        y = np.stack([dense(space, fn, 61) for fn in fns], -1)
        front = pareto_2d(y)
        lo, span = front.min(axis=0), np.ptp(front, axis=0)
        ref = np.array([-0.1, -0.1])
        true_hv = hypervolume((front - lo) / span, ref)
        for method in methods:
            ratios: dict[int, list[float]] = {n: [] for n in CHECKPOINTS}
            spent = []
            for seed in range(seeds):
                run = results[("multi", material, method, seed)]
                vals = (np.array(run.values) - lo) / span
                for n in CHECKPOINTS:
                    if n <= budget:
                        ratios[n].append(hypervolume(vals[:n], ref) / true_hv)
                spent.append(run.seconds)
            rows.append(
                [
                    f"{material}:twi+thrust",
                    method,
                    *(f"{_median(ratios[n]):.3f}" if ratios[n] else "-" for n in CHECKPOINTS),
                    f"{_median(spent):.3f}",
                ]
            )
    show(
        f"Two objectives: hypervolume / true front's, median over {seeds} seeds",
        ["problem", "method", *(f"HV@{n}" for n in CHECKPOINTS), "s/proposal"],
        rows,
    )


def print_markdown(title: str, columns: Sequence[str], rows: Sequence[Sequence[object]]) -> None:
    """A table as Markdown (docs/optimiser.md's tables are this output)."""
    print(f"{title}:\n")
    print("| " + " | ".join(columns) + " |")
    print("|" + "---|" * len(columns))
    for row in rows:
        print("| " + " | ".join(map(str, row)) + " |")
    print()


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--budget", type=int, default=30)
    ap.add_argument("--only", choices=("single", "batch", "multi"), action="append")
    ap.add_argument("--landscapes", nargs="+", default=None)
    ap.add_argument("--methods", nargs="+", default=None)
    ap.add_argument("--materials", nargs="+", default=["dragonskin", "ecoflex"])
    ap.add_argument("--jobs", type=int, default=1, help="runs at a time (processes)")
    ap.add_argument("--record", type=Path, default=None, help="JSON lines of finished runs")
    ap.add_argument("--markdown", action="store_true", help="print the tables as Markdown")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:  # one of run_all's processes (benchmarks/_workers.py)
        _single_threaded()
        serve(_worker_run)
        return
    names = args.landscapes or [
        *(f"{m}:{k}" for m in ("dragonskin", "ecoflex") for k in METRICS),
        "branin",
    ]
    parts = args.only or ["single", "batch", "multi"]
    single_methods = [m for m in args.methods or SINGLE_METHODS if m in SINGLE_METHODS]
    multi_methods = [m for m in args.methods or MULTI_METHODS if m in MULTI_METHODS]
    unknown = set(args.methods or ()) - {*SINGLE_METHODS, *MULTI_METHODS}
    if unknown:
        ap.error(
            f"--methods: unknown {sorted(unknown)}; single {SINGLE_METHODS}, multi {MULTI_METHODS}"
        )
    keys: list[RunKey] = []
    for part in parts:
        problems = args.materials if part == "multi" else names
        methods = multi_methods if part == "multi" else single_methods
        keys += [(part, p, m, s) for p in problems for m in methods for s in range(args.seeds)]
    results = run_all(keys, args.budget, args.jobs, args.record)
    show = print_markdown if args.markdown else print_table
    for part in parts:
        if part == "multi":
            multi_table(args.materials, multi_methods, args.seeds, args.budget, results, show)
        else:
            single_table(part, names, single_methods, args.seeds, args.budget, results, show)


if __name__ == "__main__":
    main()
