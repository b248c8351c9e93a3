"""The best setting by the model: where the campaign's GP puts the highest posterior mean.

The best *observed* trial of a noisy campaign is often a lucky one: the largest of many
noisy values overstates its setting. MATLAB's ``bayesopt`` reports, beside it, the
``bestPoint`` of a model-based criterion; this module gives two:

- ``model``: the feasible setting (the space's bounds, sets, speed limit and abandoned
  settings, as for a proposal) that maximises the GP's posterior mean, found with the
  proposer's own search on BoTorch's ``PosteriorMean`` (a best observed setting whose mean
  the search did not beat is kept: the maximum over the space *and* the observed settings);
- ``observed``: the completed trial whose setting has the highest posterior mean
  (bayesopt's "min-observed-mean");
- ``measured``: the completed trial with the best measured value (what ``results best``
  has always reported), with the posterior at its setting.

The GP is the one the campaign's next proposal fits: the proposer's ``_objective`` on the
completed trials, warm-started from the stored hyperparameters, under the same seeds and
deterministic torch settings. Each point carries the posterior mean and a 95 % credible
interval of the latent objective (``mean +- z_0.975 * std``, no observation noise), in the
objective's SI unit and the user's sign (a minimised metric's interval flipped back).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from scipy.stats import norm

from orchestrator.optimiser import model as gp
from orchestrator.optimiser.predictive import CachedPosterior
from orchestrator.optimiser.proposer import Proposer, _deterministic, derive_seed
from orchestrator.optimiser.space import Setting
from orchestrator.optimiser.types import Observation
from orchestrator.trial_state import TrialStatus

CREDIBILITY = 0.95


@dataclass(frozen=True)
class BestPoint:
    """A setting with the GP's posterior there (objective SI unit, the user's sign)."""

    setting: Setting
    posterior_mean: float
    posterior_std: float
    ci_low: float
    ci_high: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "frequency_hz": self.setting.frequency_hz,
            "amplitude_rad": self.setting.amplitude_rad,
            "posterior_mean": self.posterior_mean,
            "posterior_std": self.posterior_std,
            "ci_low": self.ci_low,
            "ci_high": self.ci_high,
        }


@dataclass(frozen=True)
class ModelBest:
    """The best by the model and the best observed setting by posterior mean.

    Indices are positions in the history passed in. ``nearest`` is the completed trial
    closest to the model's best in the unit box of the space (``nearest_distance``);
    ``measured`` the one with the best measured value (the earliest of equals).
    """

    model: BestPoint
    observed: BestPoint
    observed_index: int
    measured: BestPoint
    measured_index: int
    nearest_index: int
    nearest_distance: float
    n_observations: int
    credibility: float
    hyperparameters: dict[str, Any]


def model_best(
    proposer: Proposer,
    history: Sequence[Observation],
    warm_start: dict[str, Any] | None = None,
) -> ModelBest:
    """The best settings by the GP the proposer fits to ``history`` (completed trials).

    ``warm_start``: the stored hyperparameters the next proposal would start from (the last
    proposal's). ValueError with fewer than two completed trials, or for a proposer whose
    model takes the rig as an input (a best per rig is not offered).
    """
    if proposer.rig_input:
        raise ValueError("the best by the model is not offered when the rig is a model input")
    positions = [i for i, o in enumerate(history) if o.status == TrialStatus.COMPLETED]
    completed = [history[i] for i in positions]
    if len(completed) < 2:
        raise ValueError(f"the model needs two completed trials, got {len(completed)}")
    abandoned = [o.setting for o in history if o.status == TrialStatus.ABANDONED]
    n = len(completed)
    with _deterministic(derive_seed(proposer.seed, n, 2)):
        model, _believing, _fit_s, hp = proposer._objective(completed, warm_start or {}, (), None)
        return _best(proposer, model, completed, positions, abandoned, hp)


def _best(
    proposer: Proposer,
    model: Any,
    completed: Sequence[Observation],
    positions: Sequence[int],
    abandoned: Sequence[Setting],
    hp: dict[str, Any],
) -> ModelBest:
    from botorch.acquisition.analytic import PosteriorMean

    # With a twin prior the model may be the multi-task GP: seen at the rig's task.
    code, posterior = (
        (None, CachedPosterior) if proposer.prior is None else proposer.prior.posterior(hp, None)
    )
    fitted = posterior(model, rig_code=code)
    space = proposer.space
    n = len(completed)
    x_obs = np.array([[o.frequency_hz, o.amplitude_deg] for o in completed], dtype=np.float64)
    with torch.no_grad():
        means, _var = fitted.mean_and_variance(
            torch.as_tensor(space.to_unit(x_obs), dtype=gp.DTYPE)
        )
    k = int(torch.argmax(means))  # the model's sign: larger is better
    observed = _point(proposer, fitted, completed[k].setting)
    sign = 1.0 if proposer.maximize else -1.0
    m = max(range(n), key=lambda i: sign * float(completed[i].value))  # type: ignore[arg-type]
    found = proposer._finalise(
        proposer._search(PosteriorMean(fitted), abandoned, derive_seed(proposer.seed, n, 4))
    )
    best = _point(proposer, fitted, found)
    if sign * best.posterior_mean <= sign * observed.posterior_mean:
        best = observed  # the search did not beat an observed setting (a local optimum)
    u_obs = space.to_unit(x_obs)
    u_best = space.to_unit([best.setting.frequency_hz, best.setting.amplitude_deg])
    dist = np.sqrt(np.sum((u_obs - u_best) ** 2, axis=-1))
    j = int(np.argmin(dist))
    return ModelBest(
        model=best,
        observed=observed,
        observed_index=positions[k],
        measured=_point(proposer, fitted, completed[m].setting),
        measured_index=positions[m],
        nearest_index=positions[j],
        nearest_distance=float(dist[j]),
        n_observations=n,
        credibility=CREDIBILITY,
        hyperparameters=hp,
    )


def _point(proposer: Proposer, fitted: CachedPosterior, setting: Setting) -> BestPoint:
    """The posterior at ``setting`` with its credible interval, in the user's sign."""
    x = np.array([setting.frequency_hz, setting.amplitude_deg], dtype=np.float64)
    mean, std = proposer._posterior(fitted, x)
    half = float(norm.ppf(0.5 + CREDIBILITY / 2)) * std
    if not proposer.maximize:  # the GP models the negated metric
        mean = -mean
    return BestPoint(setting, mean, std, mean - half, mean + half)
