"""The best by the model (orchestrator/optimiser/model_best.py).

Truths: a closed-form surface with a known maximiser and maximum (the history is its values
plus seeded noise), and the GP's posterior computed here by BoTorch/gpytorch on a model
built in the test from the documented recipe with the fitted raw hyperparameters loaded,
so the credible interval and the maximisation are checked off the code path under test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from botorch.models import SingleTaskGP
from botorch.models.transforms.outcome import Standardize
from botorch.models.utils.gpytorch_modules import (
    get_gaussian_likelihood_with_gamma_prior,
    get_matern_kernel_with_gamma_prior,
)

from orchestrator.optimiser import Observation, Proposer, SearchSpace
from orchestrator.optimiser.model_best import model_best
from orchestrator.trial_state import TrialStatus

F_LO, F_HI, A_LO, A_HI = 0.5, 4.5, 5.0, 30.0
PEAK_U = (0.6, 0.35)  # the maximiser in the unit box
PEAK = 0.8
NOISE = 0.03
Z95 = 1.959963984540054  # the standard normal's 97.5 % quantile


def space(max_speed: float | None = None) -> SearchSpace:
    return SearchSpace.from_config(
        {"min": F_LO, "max": F_HI}, {"min": A_LO, "max": A_HI}, max_speed_deg_s=max_speed
    )


def unit(f: float, a: float) -> tuple[float, float]:
    return (f - F_LO) / (F_HI - F_LO), (a - A_LO) / (A_HI - A_LO)


def bump(f: float, a: float) -> float:
    u1, u2 = unit(f, a)
    return PEAK - 1.2 * (u1 - PEAK_U[0]) ** 2 - 0.9 * (u2 - PEAK_U[1]) ** 2


def history(fn=bump, n: int = 30, seed: int = 0) -> list[Observation]:
    rng = np.random.default_rng(seed)
    f = rng.uniform(F_LO, F_HI, n)
    a = rng.uniform(A_LO, A_HI, n)
    return [
        Observation(float(fi), float(ai), fn(fi, ai) + float(rng.normal(0, NOISE)))
        for fi, ai in zip(f, a, strict=True)
    ]


def independent_gp(hist: list[Observation], raw: dict[str, list[float]], sign: float = 1.0):
    """The documented model (Matern 5/2 ARD, BoTorch's gamma priors, Standardize) on the
    completed trials, scaled to the unit box here, with the reported raw parameters."""
    done = [o for o in hist if o.status == TrialStatus.COMPLETED]
    x = torch.tensor([unit(o.frequency_hz, o.amplitude_deg) for o in done], dtype=torch.float64)
    y = torch.tensor([[sign * float(o.value)] for o in done], dtype=torch.float64)
    model = SingleTaskGP(
        x,
        y,
        covar_module=get_matern_kernel_with_gamma_prior(ard_num_dims=2),
        likelihood=get_gaussian_likelihood_with_gamma_prior(),
        outcome_transform=Standardize(m=1),
    )
    with torch.no_grad():
        for name, p in model.named_parameters():
            p.copy_(torch.tensor(raw[name], dtype=torch.float64).reshape(p.shape))
    model.eval()
    return model


def posterior(model: SingleTaskGP, points: list[tuple[float, float]]) -> tuple[np.ndarray, ...]:
    with torch.no_grad():
        post = model.posterior(torch.tensor(points, dtype=torch.float64))
    return post.mean.reshape(-1).numpy(), post.variance.reshape(-1).sqrt().numpy()


def test_the_model_best_is_near_the_known_maximiser_and_its_interval_covers_the_maximum() -> None:
    hist = history()
    best = model_best(Proposer(space(), seed=3), hist)
    u = unit(best.model.setting.frequency_hz, best.model.setting.amplitude_deg)
    assert math.dist(u, PEAK_U) < 0.1
    assert best.model.ci_low <= PEAK <= best.model.ci_high
    truth = bump(best.model.setting.frequency_hz, best.model.setting.amplitude_deg)
    assert best.model.ci_low <= truth <= best.model.ci_high
    assert best.n_observations == 30 and best.credibility == 0.95
    # The best measured trial is the largest value of the history.
    assert best.measured_index == int(np.argmax([o.value for o in hist]))


def test_the_interval_is_the_gps_own_posterior_and_the_mean_is_maximised() -> None:
    hist = history(seed=1)
    best = model_best(Proposer(space(), seed=3), hist)
    gp = independent_gp(hist, best.hyperparameters["objective"]["raw"])
    points = [
        unit(p.setting.frequency_hz, p.setting.amplitude_deg)
        for p in (best.model, best.observed, best.measured)
    ]
    mean, std = posterior(gp, points)
    for i, p in enumerate((best.model, best.observed, best.measured)):
        assert p.posterior_mean == pytest.approx(mean[i], rel=1e-7, abs=1e-9)
        assert p.posterior_std == pytest.approx(std[i], rel=1e-6)
        assert p.ci_low == pytest.approx(mean[i] - Z95 * std[i], rel=1e-6)
        assert p.ci_high == pytest.approx(mean[i] + Z95 * std[i], rel=1e-6)
    # No setting of a dense grid has a higher posterior mean (to the search's tolerance).
    g = np.linspace(0, 1, 81)
    grid = [(float(a), float(b)) for a in g for b in g]
    assert posterior(gp, grid)[0].max() <= best.model.posterior_mean + 1e-4
    # The best observed by the model is the observed setting with the highest mean.
    observed = [unit(o.frequency_hz, o.amplitude_deg) for o in hist]
    assert best.observed_index == int(np.argmax(posterior(gp, observed)[0]))


def test_the_gp_is_the_one_the_next_proposal_fits() -> None:
    hist = history(seed=2, n=20)
    proposer = Proposer(space(), seed=5)
    warm = proposer.propose(hist[:-1]).hyperparameters
    best = model_best(proposer, hist, warm)
    proposal = proposer.propose(hist, warm)
    assert proposal.phase == "model"
    gp = independent_gp(hist, best.hyperparameters["objective"]["raw"])
    s = proposal.setting
    mean, std = posterior(gp, [unit(s.frequency_hz, s.amplitude_deg)])
    assert proposal.posterior_mean == pytest.approx(mean[0], rel=1e-9)
    assert proposal.posterior_std == pytest.approx(std[0], rel=1e-7)


def test_minimising_gives_the_same_setting_and_the_negated_interval() -> None:
    hist = history(seed=4)
    flipped = [Observation(o.frequency_hz, o.amplitude_deg, -float(o.value)) for o in hist]
    up = model_best(Proposer(space(), seed=3), hist)
    down = model_best(Proposer(space(), seed=3, maximize=False), flipped)
    assert down.model.setting == up.model.setting
    assert down.model.posterior_mean == pytest.approx(-up.model.posterior_mean)
    assert down.model.ci_low == pytest.approx(-up.model.ci_high)
    assert down.model.ci_high == pytest.approx(-up.model.ci_low)
    assert down.measured_index == up.measured_index


def test_the_model_best_respects_the_speed_limit_and_abandoned_settings() -> None:
    # A surface rising in f and A: its maximum over the feasible set lies on 4 A f = v.
    v = 240.0
    s = space(max_speed=v)

    def rising(f: float, a: float) -> float:
        u1, u2 = unit(f, a)
        return u1 + u2

    hist = [o for o in history(rising, n=40, seed=6) if s.is_feasible(o.setting)]
    hist.append(Observation(2.4, 25.0, None, TrialStatus.ABANDONED))  # on the limit's curve
    best = model_best(Proposer(s, seed=3), hist)
    setting = best.model.setting
    assert s.is_feasible(setting, [Observation(2.4, 25.0, None, "abandoned").setting])
    assert setting.speed_deg_s() > 0.9 * v  # it went to the limit, not inside it


def test_too_few_trials_are_refused() -> None:
    with pytest.raises(ValueError, match="two completed trials"):
        model_best(Proposer(space()), history(n=1))
