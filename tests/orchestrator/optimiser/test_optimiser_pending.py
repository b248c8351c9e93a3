"""Pending trials in proposals (several rigs at once): the kriging believer and no repeats.

Independent truths: the conditioned GP is checked against the closed form of Gaussian
conditioning on one noisy observation, with the prior posterior's own (co)variances taken
from gpytorch; "the same setting" is the optimiser's documented tolerance, checked on the
proposals it returns.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from orchestrator.optimiser import Observation, Proposer, SearchExhausted, SearchSpace, Setting
from orchestrator.optimiser import model as gp
from orchestrator.optimiser.design import same_setting
from orchestrator.optimiser.pending import believe


def bump(f: float, a: float) -> float:
    return math.exp(-(((f - 2.0) / 1.2) ** 2) - ((a - 20.0) / 15.0) ** 2)


def box_space() -> SearchSpace:
    return SearchSpace.from_config(
        frequency={"min": 1.0, "max": 5.0}, amplitude={"min": 5, "max": 30}
    )


def history(points: list[tuple[float, float]]) -> list[Observation]:
    return [Observation(f, a, bump(f, a)) for f, a in points]


SPREAD = [(1.3, 8.0), (4.6, 27.0), (3.2, 12.0), (1.8, 25.0), (4.0, 6.0), (2.4, 18.0)]


def test_the_believer_keeps_the_mean_and_shrinks_the_variance_in_closed_form() -> None:
    rng = np.random.default_rng(3)
    x = rng.random((9, 2))
    y = np.sin(3 * x[:, 0]) + x[:, 1] + 0.05 * rng.normal(size=9)
    model, _ = gp.fit(x, y)
    x_p = np.array([[0.35, 0.6]])
    probe = torch.as_tensor(np.vstack([x_p, rng.random((4, 2))]))
    with torch.no_grad():
        before = model.posterior(probe)
        mean0 = before.mean.squeeze(-1)
        cov0 = before.distribution.covariance_matrix  # latent f, outcome units
        after = believe(model, x_p).posterior(probe)
        mean1, var1 = after.mean.squeeze(-1), after.variance.squeeze(-1)
    noise = gp.noise_std(model) ** 2
    # Conditioning on y_p = mean(x_p) with noise s2: mean(x) + c(x)(y_p - mean(x_p))/(v + s2)
    # is mean(x) everywhere; var(x) - c(x)^2 / (v_p + s2), which at x_p is v s2 / (v + s2).
    v_p, c = cov0[0, 0], cov0[:, 0]
    assert torch.allclose(mean1, mean0, rtol=1e-9, atol=1e-9)
    expected = torch.diagonal(cov0) - c**2 / (v_p + noise)
    assert torch.allclose(var1, expected, rtol=1e-6, atol=1e-12)
    assert float(var1[0]) == pytest.approx(float(v_p * noise / (v_p + noise)), rel=1e-6)
    assert float(var1[0]) < float(v_p)


@pytest.mark.parametrize("acquisition", ["ei_plus", "log_ei", "ucb", "ei_per_second_plus"])
def test_concurrent_model_proposals_are_never_at_one_setting(acquisition: str) -> None:
    space = box_space()
    proposer = Proposer(space, acquisition=acquisition, initial_design=4, seed=2)
    seen = history(SPREAD)
    first = proposer.propose(seen)
    second = proposer.propose(seen, pending=[first.setting])
    third = proposer.propose(seen, pending=[first.setting, second.setting])
    assert first.phase == second.phase == third.phase == "model"
    chosen = [first.setting, second.setting, third.setting]
    for i in range(3):
        for j in range(i):
            assert not same_setting(space, chosen[i], chosen[j]), (i, j, chosen)


def test_initial_design_and_grid_skip_pending_settings() -> None:
    space = box_space()
    proposer = Proposer(space, initial_design=4, seed=1)
    one = proposer.propose([])
    two = proposer.propose([], pending=[one.setting])
    assert two.phase == "initial" and not same_setting(space, one.setting, two.setting)
    grid = [Setting(1.0, 5.0), Setting(2.0, 10.0)]
    sweep = Proposer(space, acquisition="grid", grid=grid)
    assert sweep.propose([], pending=[grid[0]]).setting == grid[1]


def test_the_initial_design_counts_running_trials_and_the_model_needs_two_results() -> None:
    """``initial_design: 4`` means four design trials started, wherever they run: two
    completed and two running end the design; one completed and three running do not (a GP
    needs two results)."""
    space = box_space()
    proposer = Proposer(space, initial_design=4, seed=1)
    done = history(SPREAD[:2])
    running = [Setting(f, a) for f, a in SPREAD[2:4]]
    assert proposer.propose(done, pending=running).phase == "model"
    assert proposer.propose(done[:1], pending=[*running, Setting(*SPREAD[4])]).phase == "initial"
    assert proposer.propose(done).phase == "initial"  # one rig: four results, as before
    assert proposer.propose(history(SPREAD[:4])).phase == "model"


def test_a_discrete_space_repeats_a_pending_setting_only_when_it_is_used_up() -> None:
    space = SearchSpace.from_config(frequency={"values": [1.0, 2.0]}, amplitude={"values": [10]})
    proposer = Proposer(space, acquisition="ei_plus", initial_design=2, seed=0)
    seen = history([(1.0, 10.0), (2.0, 10.0)])  # both cells measured: the model phase
    first = proposer.propose(seen)
    second = proposer.propose(seen, pending=[first.setting])
    assert not same_setting(space, first.setting, second.setting)
    # Both cells running: the only settings left are pending ones, and one of them repeats.
    third = proposer.propose(seen, pending=[first.setting, second.setting])
    assert any(same_setting(space, third.setting, s) for s in (first.setting, second.setting))
    # In the initial design a space whose every cell is tried or running has nothing new.
    fresh = Proposer(space, initial_design=3, seed=0)
    with pytest.raises(SearchExhausted):
        fresh.propose(history([(1.0, 10.0)]), pending=[Setting(2.0, 10.0)])


def test_random_search_draws_again_for_a_pending_setting() -> None:
    space = SearchSpace.from_config(
        frequency={"values": [1.0, 2.0, 3.0]}, amplitude={"values": [10]}
    )
    proposer = Proposer(space, acquisition="random", seed=4)
    first = proposer.propose([])
    again = proposer.propose([], pending=[first.setting])
    assert not same_setting(space, again.setting, first.setting)
    last = proposer.propose([], pending=[first.setting, again.setting])
    assert not any(same_setting(space, last.setting, s) for s in (first.setting, again.setting))


def test_the_ei_incumbent_comes_from_observed_settings_only() -> None:
    from orchestrator.optimiser import acquisition as acq
    from orchestrator.optimiser.pending import believe, excluding
    from orchestrator.optimiser.predictive import CachedPosterior

    space = box_space()
    seen = history(SPREAD)
    x = space.to_unit([[o.frequency_hz, o.amplitude_deg] for o in seen])
    model, _ = gp.fit(x, np.array([o.value for o in seen]))
    with torch.no_grad():  # the truth: best posterior mean at the observed inputs
        expected = float(model.posterior(torch.as_tensor(x)).mean.max())
    pending = [Setting(2.0, 20.0)]  # at the optimum: its believed mean beats every observation
    believer = believe(model, space.to_unit([[2.0, 20.0]]))
    raw = acq.make("ei_plus", CachedPosterior(believer))
    assert float(raw.best_f) > expected  # the believed point would raise the bar
    wrapped = excluding(raw, space, pending, model)
    assert float(raw.best_f) == pytest.approx(expected, rel=1e-9)
    assert wrapped is not raw
