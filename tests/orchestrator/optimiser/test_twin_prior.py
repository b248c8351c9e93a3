"""A twin's landscape as a second task of the GP (``optimiser.prior``, issue 31).

Independent truths: landscapes known in closed form (a prior equal to the rig's landscape, its
negation, its values shuffled over the design: by construction related, anti-related and
unrelated), the hidden rig's best from a sweep of every cell of a finite space evaluated on
the twin itself in the test, the fitted task covariance read back from gpytorch's own
module, and pending settings given by the test.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import replace

import gpytorch
import numpy as np
import pytest
import torch

from orchestrator.optimiser import Observation, Proposer, SearchSpace, Setting
from orchestrator.optimiser.design import same_setting
from orchestrator.optimiser.task_prior import MAX_TWIN_NOISE_FRACTION, MIN_CORRELATION, TaskPrior

SPACE = SearchSpace.from_config(
    frequency={"min": 0.5, "max": 4.5, "unit": "hz"},
    amplitude={"min": 5, "max": 30},
    f0_hz=3.2,
    max_speed_deg_s=480,
)


@pytest.fixture(autouse=True)
def _one_thread() -> Iterator[None]:
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with gpytorch.settings.max_cholesky_size(10**6):
            yield
    finally:
        torch.set_num_threads(threads)


def bump(f: float, a: float) -> float:
    """The rig's landscape: one bump, peak 1 at 2 Hz, 20 deg."""
    return math.exp(-(((f - 2.0) / 1.0) ** 2) - ((a - 20.0) / 10.0) ** 2)


def design(n: int = 24) -> list[tuple[float, float]]:
    rng = np.random.default_rng(11)
    points = []
    while len(points) < n:
        f, a = rng.uniform(0.5, 4.5), rng.uniform(5, 30)
        if 4 * a * f <= 480:
            points.append((f, a))
    return points


def prior_of(fn: Callable[[float, float], float], name: str, shuffle: bool = False) -> TaskPrior:
    points = design()
    values = np.array([fn(f, a) for f, a in points])
    if shuffle:
        values = np.random.default_rng(5).permutation(values)
    return TaskPrior(name, np.asarray(SPACE.to_unit(np.array(points))), values)


def campaign(prior: TaskPrior, trials: int, seed: int = 1) -> list[dict[str, object]]:
    """Proposals' prior records of a campaign measuring ``bump`` (noise 0.01)."""
    proposer = Proposer(SPACE, seed=seed, prior=prior)
    history: list[Observation] = []
    warm = None
    records = []
    rng = np.random.default_rng(seed)
    for _ in range(trials):
        p = proposer.propose(history, warm)
        warm = p.hyperparameters
        records.append(p.hyperparameters.get("prior", {}))
        s = p.setting
        value = bump(s.frequency_hz, s.amplitude_deg) + 0.01 * rng.normal()
        history.append(Observation(s.frequency_hz, s.amplitude_deg, value))
    return records


def test_a_prior_like_the_rig_is_used_with_a_high_correlation() -> None:
    records = campaign(prior_of(lambda f, a: 0.9 * bump(f, a) + 0.05, "same"), trials=7)
    assert records[:4] == [{}] * 4  # the initial design needs no model
    for r in records[4:]:
        assert r["model"] == "multitask"
        assert isinstance(r["correlation"], float) and r["correlation"] > 0.9
        assert r["noise_fraction"] < 0.01  # a smooth, noise-free landscape
        assert r["twin"] == "same" and r["points"] == 24


@pytest.mark.parametrize("kind", ["negated", "moved", "shuffled"])
def test_the_guard_falls_back_to_the_plain_gp_on_an_unrelated_prior(kind: str) -> None:
    if kind == "negated":
        prior = prior_of(lambda f, a: -bump(f, a), kind)
    elif kind == "moved":  # a bump elsewhere: where this prior is high, the rig is low
        prior = prior_of(lambda f, a: math.exp(-(((f - 4) / 0.7) ** 2) - ((a - 8) / 6) ** 2), kind)
    else:
        prior = prior_of(bump, kind, shuffle=True)
    records = campaign(prior, trials=9)
    last = records[-1]
    assert last["model"] == "plain"
    if kind != "shuffled":  # a smooth landscape running against the rig's: uncorrelated
        assert isinstance(last["correlation"], float) and last["correlation"] < MIN_CORRELATION
    else:  # no structure at all: the twin's values are fitted as noise
        assert last["noise_fraction"] > MAX_TWIN_NOISE_FRACTION


def test_pending_settings_are_believed_and_not_proposed_again() -> None:
    prior = prior_of(bump, "same")
    proposer = Proposer(SPACE, seed=2, prior=prior)
    history = [Observation(f, a, bump(f, a)) for f, a in design(30)[24:30]]
    pending = [Setting(2.0, 20.0), Setting(1.8, 22.0)]  # the bump's top, running elsewhere
    p = proposer.propose(history, pending=pending)
    assert p.hyperparameters["prior"]["model"] == "multitask"
    assert not any(same_setting(SPACE, p.setting, s) for s in pending)
    alone = proposer.propose(history)
    assert alone.setting != p.setting  # the pending trials changed the proposal


def test_a_minimising_campaign_gets_the_twin_in_its_own_sign() -> None:
    # Minimising -bump is maximising bump: the same prior, values as the objective reads.
    prior = prior_of(lambda f, a: -bump(f, a), "negated")
    proposer = Proposer(SPACE, seed=1, prior=prior, maximize=False)
    history = [Observation(f, a, -bump(f, a)) for f, a in design(30)[24:30]]
    p = proposer.propose(history)
    assert p.hyperparameters["prior"]["model"] == "multitask"
    assert p.hyperparameters["prior"]["correlation"] > 0.9


# ---------------------------------------------------------------------------- on the twin

FREQUENCIES = [1.0 + 0.5 * i for i in range(8)]
AMPLITUDES = [10.0, 18.0, 26.0]
TWIN_SPACE = SearchSpace.from_config(
    frequency={"values": FREQUENCIES, "unit": "hz"},
    amplitude={"values": AMPLITUDES},
    f0_hz=3.2,
    max_speed_deg_s=480,
)
GOOD_PRIOR_BOUND = 6  # trials to within 2 % of the hidden best, with the good prior


def test_a_good_prior_reaches_the_hidden_twins_best_within_the_bound() -> None:
    from drivers.sim.presets import PRESETS
    from drivers.sim.twin import Twin

    base = PRESETS["dragonskin"]
    hidden = replace(base, f0_hz=base.f0_hz * 1.12, drag_coefficient=base.drag_coefficient * 0.8)
    fitted = replace(hidden, f0_hz=hidden.f0_hz * 1.03)  # a fit's few-% residual error

    def twi(params: object) -> Callable[[float, float], float]:
        twin = Twin(params)  # type: ignore[arg-type]
        return lambda f, a: twin.true_metrics(
            f, math.radians(a), warmup_cycles=2, measured_cycles=3, sample_rate_hz=250
        )["twi"]

    truth = twi(hidden)
    sweep = {(f, a): truth(f, a) for f in FREQUENCIES for a in AMPLITUDES if 4 * a * f <= 480}
    best = max(sweep.values())
    target = best - 0.02 * abs(best)
    cells = [(f, a) for f in FREQUENCIES[1::2] for a in AMPLITUDES]
    prior_fn = twi(fitted)
    prior = TaskPrior(
        "fitted",
        np.asarray(TWIN_SPACE.to_unit(np.array(cells))),
        np.array([prior_fn(f, a) for f, a in cells]),
    )
    proposer = Proposer(TWIN_SPACE, seed=0, prior=prior)
    history: list[Observation] = []
    for n in range(1, len(sweep) + 1):  # noqa: B007 (n is read after the loop)
        s = proposer.propose(history).setting
        value = sweep[(s.frequency_hz, s.amplitude_deg)]
        if value >= target:
            break
        history.append(Observation(s.frequency_hz, s.amplitude_deg, value))
    assert value >= target
    assert n <= GOOD_PRIOR_BOUND


def test_the_best_by_the_model_reads_the_rigs_task() -> None:
    from orchestrator.optimiser.model_best import model_best

    # The twin has the rig's shape at half its scale, 0.3 higher: correlated, not equal.
    prior = prior_of(lambda f, a: 0.5 * bump(f, a) + 0.3, "scaled")
    history = [Observation(f, a, bump(f, a)) for f, a in design(40)[24:40]]
    best = model_best(Proposer(SPACE, seed=3, prior=prior), history)
    assert best.hyperparameters["prior"]["model"] == "multitask"
    # The posterior at the best measured setting is the rig's value there, not the twin's.
    top = max(history, key=lambda o: o.value or 0.0)
    assert best.measured.setting == top.setting
    twin_there = 0.5 * bump(top.frequency_hz, top.amplitude_deg) + 0.3
    assert abs(twin_there - bump(top.frequency_hz, top.amplitude_deg)) > 0.05
    assert best.measured.posterior_mean == pytest.approx(top.value, abs=0.02)
