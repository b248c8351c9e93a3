"""The fitted twin as a prior (``optimiser.prior``): trials to the hidden rig's best.

``python -m benchmarks.bench_twin_prior [--seeds 10] [--budget 30]``

Each seed is a hidden rig: the Dragon Skin twin with its stiffness (Young's modulus), drag
coefficient and servo lag each multiplied by a factor drawn uniformly from 0.7..1.3
(benchmarks/twin_fit_study.py's ``hidden_params``), unknown to the campaign. The campaign
searches the paper's space (f/f0 0.1..1.5 with f0 = 3.2 Hz, A 5..30 deg, 4 A f <= 480 deg/s;
benchmarks/bench_optimiser.py) for the hidden rig's TWI, with ``ei_plus`` and an initial
design of 4, in three arms:

- **plain**: no prior;
- **fitted**: the prior is the twin *fitted to the hidden rig* by ``fit_twin``
  (drivers/sim/twin_fit.py) from three short trials of it (twin_fit_study's ``RECORDED``:
  1 + 3 cycles at 1.0 Hz / 20 deg, 2.0 Hz / 20 deg, 3.0 Hz / 14 deg, recorded as the rig's
  host stores them), its TWI on the prior's 24-point design;
- **wrong**: the prior is the other material's twin (the Eco-Flex preset), unfitted.

The prior's design and values are those a campaign computes (orchestrator/campaign/
twin_prior.py: the seeded Sobol design, the twin's noise-free TWI at 250 Hz over 2 + 3
cycles). The hidden rig's TWI is its twin's, evaluated once on a 16 x 6 grid with the same
settings, cached in benchmarks/output/ and interpolated with a cubic spline (as
bench_optimiser); its best is the best of a 201 x 201 sweep of that interpolant. Observations
are noise-free. The table: per arm, the median over seeds of the trials until one comes
within 2 % of the hidden best (``budget + 1`` when none does), and the ratio to plain.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, replace

import numpy as np
from numpy.typing import NDArray

from benchmarks._table import print_table
from benchmarks.bench_optimiser import OUTPUT, TOLERANCE, _twin_key, best_value, paper_space
from orchestrator.optimiser import Observation, Proposer, SearchSpace

Landscape = Callable[[float, float], float]
ARMS = ("plain", "fitted", "wrong")
PRIOR_POINTS = 24
GRID_F, GRID_A = 16, 6


def hidden_factors(seed: int) -> tuple[float, float, float]:
    """(stiffness, drag, lag) factors of one hidden rig, each uniform in 0.7..1.3."""
    u = np.random.default_rng(np.random.SeedSequence([seed, 2718])).uniform(0.7, 1.3, 3)
    return float(u[0]), float(u[1]), float(u[2])


def _value(params: object) -> Landscape:
    from drivers.sim.twin import Twin
    from orchestrator.campaign.twin_prior import MEASURED_CYCLES, SAMPLE_RATE_HZ, WARMUP_CYCLES

    twin = Twin(params)  # type: ignore[arg-type]

    def fn(f_hz: float, a_deg: float) -> float:
        m = twin.true_metrics(
            f_hz,
            math.radians(a_deg),
            warmup_cycles=WARMUP_CYCLES,
            measured_cycles=MEASURED_CYCLES,
            sample_rate_hz=SAMPLE_RATE_HZ,
        )
        return float(m["twi"])

    return fn


def _key(params: object) -> str:
    text = json.dumps(asdict(params), sort_keys=True)  # type: ignore[call-overload]
    return hashlib.sha256((_twin_key() + text).encode()).hexdigest()[:16]


def grid_landscape(params: object, space: SearchSpace) -> Landscape:
    """The twin's TWI on a cached grid over the space's box, interpolated (cubic)."""
    from scipy.interpolate import RegularGridInterpolator

    path = OUTPUT / f"prior_twi_{_key(params)}_{GRID_F}x{GRID_A}.npz"
    if path.exists():
        with np.load(path, allow_pickle=False) as z:
            f_hz, a_deg, twi = z["f_hz"], z["a_deg"], z["twi"]
    else:
        (f_lo, a_lo), (f_hi, a_hi) = space.bounds
        f_hz, a_deg = np.linspace(f_lo, f_hi, GRID_F), np.linspace(a_lo, a_hi, GRID_A)
        fn = _value(params)
        twi = np.array([[fn(float(f), float(a)) for a in a_deg] for f in f_hz])
        OUTPUT.mkdir(parents=True, exist_ok=True)
        np.savez(path, f_hz=f_hz, a_deg=a_deg, twi=twi)
    interp = RegularGridInterpolator((f_hz, a_deg), twi, method="cubic")
    return lambda f, a: float(interp([[f, a]])[0])


def fitted_params(seed: int) -> object:
    """The twin fitted to three short trials of the hidden rig (cached)."""
    from benchmarks.twin_fit_study import RECORDED, hidden_params
    from drivers.sim.presets import PRESETS
    from drivers.sim.twin import Twin
    from drivers.sim.twin_fit import fit_twin
    from drivers.waveform import Waveform
    from tests.testing.recordings import rig_recording

    hidden = hidden_params(*hidden_factors(seed))
    path = OUTPUT / f"prior_fit_{_key(hidden)}.json"
    if path.exists():
        return replace(PRESETS["dragonskin"], **json.loads(path.read_text()))
    twin = Twin(hidden, seed=7)
    waves = [Waveform(f, a, warmup_cycles=1, measured_cycles=3) for f, a in RECORDED]
    fit = fit_twin(PRESETS["dragonskin"], [rig_recording(twin, w, k) for k, w in enumerate(waves)])
    OUTPUT.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(dict(fit.fitted)))
    return fit.params


def prior_of(params: object, space: SearchSpace, seed: int, name: str) -> object:
    """The TaskPrior a campaign with this twin computes (its design, the twin's TWI)."""
    from orchestrator.campaign.twin_prior import DESIGN_STREAM
    from orchestrator.optimiser.design import design_candidates
    from orchestrator.optimiser.task_prior import TaskPrior

    design_seed = int(np.random.SeedSequence([seed, DESIGN_STREAM]).generate_state(1)[0])
    points: list[tuple[float, float]] = []
    for s in design_candidates(space, design_seed):
        if len(points) == PRIOR_POINTS:
            break
        points.append((s.frequency_hz, s.amplitude_deg))
    fn = _value(params)
    values: NDArray[np.float64] = np.array([fn(f, a) for f, a in points])
    x = np.asarray(space.to_unit(np.array(points)), dtype=np.float64)
    return TaskPrior(name, x, values)


def trials_to_target(
    space: SearchSpace, fn: Landscape, target: float, seed: int, budget: int, prior: object
) -> tuple[int, str]:
    """(1-based trial that first reaches ``target`` or budget + 1, models used: m/p counts)."""
    prop = Proposer(space, seed=seed, prior=prior)  # type: ignore[arg-type]
    hist: list[Observation] = []
    warm = None
    models = {"multitask": 0, "plain": 0}
    for i in range(1, budget + 1):
        p = prop.propose(hist, warm)
        warm = p.hyperparameters or warm
        record = p.hyperparameters.get("prior")
        if isinstance(record, dict):
            models[record["model"]] += 1
        v = fn(p.setting.frequency_hz, p.setting.amplitude_deg)
        if v >= target:
            return i, f"{models['multitask']}/{models['plain']}"
        hist.append(Observation(p.setting.frequency_hz, p.setting.amplitude_deg, v))
    return budget + 1, f"{models['multitask']}/{models['plain']}"


def run(seeds: int, budget: int) -> None:
    from benchmarks.twin_fit_study import hidden_params
    from drivers.sim.presets import PRESETS

    space = paper_space()
    runs: dict[str, list[int]] = {arm: [] for arm in ARMS}
    for seed in range(seeds):
        t0 = time.perf_counter()
        hidden = hidden_params(*hidden_factors(seed))
        fn = grid_landscape(hidden, space)
        best = best_value(space, fn)
        target = best - TOLERANCE * abs(best)
        priors = {
            "plain": None,
            "fitted": prior_of(fitted_params(seed), space, seed, "fitted"),
            "wrong": prior_of(PRESETS["ecoflex"], space, seed, "ecoflex"),
        }
        line = []
        for arm in ARMS:
            n, models = trials_to_target(space, fn, target, seed, budget, priors[arm])
            runs[arm].append(n)
            line.append(f"{arm} {n} ({models})")
        factors = ", ".join(f"{x:.2f}" for x in hidden_factors(seed))
        took = time.perf_counter() - t0
        print(f"  seed {seed} [{factors}] best {best:.4f}: {'; '.join(line)} ({took:.0f} s)")
    plain = float(np.median(runs["plain"]))
    rows = []
    for arm in ARMS:
        med = float(np.median(runs[arm]))
        shown = f">{budget}" if med > budget else f"{med:g}"
        rows.append([arm, shown, f"{med / plain:.2f}", " ".join(map(str, runs[arm]))])
    print_table(
        f"Trials to within {TOLERANCE:.0%} of the hidden rig's best TWI (median of {seeds} "
        f"hidden rigs, ei_plus, budget {budget})",
        ["prior", "median trials", "vs plain", "per seed"],
        rows,
    )


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--budget", type=int, default=30)
    args = ap.parse_args(argv)
    run(args.seeds, args.budget)


if __name__ == "__main__":
    main()
