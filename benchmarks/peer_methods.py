"""The methods that bench_peers.py compares, each run to a budget on one problem.

The project's proposers (``ei_plus``, ``log_ei``, its ``random`` phase; ``qlognehvi`` for two
objectives), Optuna's samplers (TPE, GPSampler, NSGA-II) and Ax's Client. Each
searches the unit square mapped onto the feasible settings by the project's own box map, so
none proposes a setting the rig refuses; the peers are imported inside the functions that
run them (they are the optional ``bench`` extra).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from orchestrator.optimiser import Observation, Proposer, SearchSpace, Setting
from orchestrator.optimiser.space import from_box

Landscape = Callable[[float, float], float]
# The project's: ei_plus (the paper's setting, the default), log_ei (plain EI, no plus rule:
# the setting whose late trials refine) and its seeded random phase.
PROJECT_METHODS = ("ei_plus", "log_ei", "random")


@dataclass
class RunOutcome:
    """One method's run on one problem: the values in trial order (a list of objective
    values per trial for two objectives), the mean wall seconds per proposal, and for the
    project's model acquisitions how many model-phase proposals there were and how many of
    them needed the plus rule's retry."""

    values: list[Any]
    seconds: float
    model_proposals: int = 0
    retried: int = 0


def run_project(
    space: SearchSpace, fn: Landscape, acquisition: str, seed: int, budget: int, batch: int
) -> RunOutcome:
    """The project's proposer (``batch`` pending-aware proposals per round), warm-started
    from the previous proposal as a campaign is, so the seconds are a campaign's."""
    prop = Proposer(space, acquisition=acquisition, seed=seed)
    history: list[Observation] = []
    out = RunOutcome([], 0.0)
    warm = None
    spent = 0.0
    while len(out.values) < budget:
        pending: list[Setting] = []
        for _ in range(min(batch, budget - len(out.values))):
            t0 = time.perf_counter()
            p = prop.propose(history, warm, pending)
            spent += time.perf_counter() - t0
            warm = p.hyperparameters or warm
            pending.append(p.setting)
            if p.phase == "model":
                out.model_proposals += 1
                out.retried += p.overexploit_retries > 0
        for s in pending:
            v = fn(s.frequency_hz, s.amplitude_deg)
            history.append(Observation(s.frequency_hz, s.amplitude_deg, v))
            out.values.append(v)
    out.seconds = spent / budget
    return out


def _optuna_sampler(name: str, seed: int, batch: int, n_objectives: int = 1):  # type: ignore[no-untyped-def]
    import optuna

    if name == "optuna_tpe":
        return optuna.samplers.TPESampler(seed=seed, constant_liar=batch > 1)
    if name == "optuna_gp":
        return optuna.samplers.GPSampler(seed=seed)
    if name == "optuna_nsga2":
        return optuna.samplers.NSGAIISampler(seed=seed, population_size=10)
    raise ValueError(f"no Optuna sampler is called {name!r}")


def run_optuna(
    space: SearchSpace,
    fns: Sequence[Landscape],
    name: str,
    seed: int,
    budget: int,
    batch: int = 1,
) -> RunOutcome:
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
    return RunOutcome(values, spent / budget)


def run_ax(space: SearchSpace, fn: Landscape, seed: int, budget: int, batch: int = 1) -> RunOutcome:
    """Ax's Client (default generation strategy) over the unit square, batches of ``batch``."""
    import logging

    from ax import Client, RangeParameterConfig

    # Ax gives each of its modules a logger of its own at INFO: quiet them all.
    for name in list(logging.root.manager.loggerDict):
        if name == "ax" or name.startswith("ax."):
            logging.getLogger(name).setLevel(logging.ERROR)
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
    return RunOutcome(values, spent / budget)


def run_single(
    space: SearchSpace, fn: Landscape, method: str, seed: int, budget: int, batch: int
) -> RunOutcome:
    if method in PROJECT_METHODS:
        return run_project(space, fn, method, seed, budget, batch)
    if method == "ax":
        return run_ax(space, fn, seed, budget, batch)
    out = run_optuna(space, [fn], method, seed, budget, batch)
    out.values = [v[0] for v in out.values]
    return out


def run_multi(
    space: SearchSpace, fns: Sequence[Landscape], method: str, seed: int, budget: int
) -> RunOutcome:
    """Two objectives: the project's ``qlognehvi`` or random, or an Optuna sampler."""
    if method not in ("qlognehvi", "random"):
        return run_optuna(space, fns, method, seed, budget)
    from orchestrator.optimiser.outcome_proposer import OutcomeProposer, OutcomeSpec

    prop = OutcomeProposer(space, OutcomeSpec((True,) * len(fns)), method, seed=seed)
    history: list[Observation] = []
    values: list[list[float]] = []
    warm = None
    spent = 0.0
    while len(values) < budget:
        t0 = time.perf_counter()
        p = prop.propose(history, warm)
        spent += time.perf_counter() - t0
        warm = p.hyperparameters or warm
        s = p.setting
        v = [fn(s.frequency_hz, s.amplitude_deg) for fn in fns]
        history.append(Observation(s.frequency_hz, s.amplitude_deg, v[0], outcomes=tuple(v)))
        values.append(v)
    return RunOutcome(values, spent / budget)
