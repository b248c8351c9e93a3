"""Pending trials in a proposal: what several rigs running at once do to the acquisition.

With several workers on one campaign, a proposal is made while other trials are still
running: their settings are known, their results are not. Two rules keep the workers from
measuring the same thing twice (docs/multi-rig.md):

1. **The kriging believer** (Ginsbourger, Le Riche and Carraro, 2010) for every model-based
   acquisition. The GP fitted to the completed trials is conditioned on each pending setting
   at its own posterior mean (BoTorch's ``condition_on_observations``, the fantasy-model
   machinery, with the hyperparameters unchanged). Believing the mean moves no mean anywhere
   (the "observation" equals the prediction) but shrinks the variance around the pending
   settings, so EI, EI per second and UCB look elsewhere. The exploration-ratio test of
   expected-improvement-plus then runs on the conditioned model exactly as in the single-rig
   case: a point whose posterior std is below ``exploration_ratio`` times the noise std is
   over-exploiting, and the kernel's signal variance is scaled up and the search repeated.
   Our acquisitions are all analytic (one point at a time, on a cached exact posterior);
   BoTorch's ``X_pending`` argument exists only for its Monte-Carlo q-batch acquisitions,
   which this optimiser does not use, so conditioning the model is how pending points enter.
2. **No two trials at one setting** while the space has another: the acquisition is pushed
   to a floor at every setting that is the same as a pending one (``same_setting``), and the
   initial design, grid and random phases skip pending settings as they skip tried ones.
   Only when nothing else is feasible (a finite space used up) may a pending setting repeat.

With no pending trials nothing here changes a proposal: the single-rig campaign, and its
exact resume, are as before.

When the rig is an input of the model (campaign ``rigs.differ``, orchestrator/optimiser/
rigs_model.py) each pending setting is believed at its own rig (the third column of
``x_pending_unit`` is that rig's code), a pending setting is excluded whatever rig runs it,
and the EI incumbent is the best posterior mean at the observed settings on the target rig.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
import torch
from botorch.acquisition import AcquisitionFunction
from torch import Tensor

if TYPE_CHECKING:
    from botorch.models import SingleTaskGP
    from numpy.typing import NDArray

    from orchestrator.optimiser.predictive import CachedPosterior
    from orchestrator.optimiser.space import SearchSpace, Setting

# Where the acquisition is pushed at a pending setting: far below any log-EI or UCB value a
# real candidate has, yet finite (L-BFGS-B and the argmax need no special case for it).
EXCLUDED_VALUE = -1e12


def believe(model: SingleTaskGP, x_pending_unit: NDArray[np.float64]) -> SingleTaskGP:
    """The GP conditioned on the pending settings at its own posterior mean (eval mode).

    ``x_pending_unit`` has the GP's inputs: ``(p, 2)`` unit-box settings, or ``(p, 3)`` with
    each pending trial's rig code for the rig model.
    """
    if len(x_pending_unit) == 0:
        return model
    d = model.train_inputs[0].shape[-1]
    x = torch.as_tensor(np.asarray(x_pending_unit, dtype=np.float64).reshape(-1, d))
    with torch.no_grad():
        mean = model.posterior(x).mean  # outcome units, (p, 1)
        # The fantasy model keeps the fitted hyperparameters and the outcome transform; the
        # believed values enter as observations with the fitted (homoskedastic) noise.
        believer = model.condition_on_observations(x, mean)
    believer.eval()
    return believer  # type: ignore[return-value]  # a SingleTaskGP (BoTorch types it wider)


class ExcludingPending(AcquisitionFunction):
    """``acqf`` with every setting the same as a pending one pushed to ``EXCLUDED_VALUE``.

    Works on unit-box inputs ``(..., 1, 2)``; ``tolerance`` is the unit-box half-width of
    ``same_setting`` (a relative tolerance on each axis's span).
    """

    def __init__(self, acqf: AcquisitionFunction, x_pending_unit: Tensor, tolerance: float):
        super().__init__(acqf.model)
        self.acqf = acqf
        self.x_pending = x_pending_unit
        self.tolerance = float(tolerance)

    def forward(self, X: Tensor) -> Tensor:
        value = self.acqf(X)
        point = X[..., 0, :].unsqueeze(-2)  # (..., 1, 2) against (p, 2)
        same = ((point - self.x_pending).abs() <= self.tolerance).all(-1).any(-1)
        return torch.where(same, torch.full_like(value, EXCLUDED_VALUE), value)


def excluding(
    acqf: AcquisitionFunction,
    space: SearchSpace,
    pending: Sequence[Setting],
    observed_model: SingleTaskGP | None = None,
    rig_code: float | None = None,
    posterior: type[CachedPosterior] | None = None,
) -> AcquisitionFunction:
    """``acqf`` unchanged without pending trials, else wrapped in :class:`ExcludingPending`.

    With ``observed_model`` (the GP before it believed anything) the EI incumbent is the
    best posterior mean at the *observed* settings only: a believed value is a guess, and
    letting it raise the bar made the parallel campaign explore more than it gains
    (benchmarks/bench_multi_rig.py: 1.50x the sequential trials with, 1.33x without).
    ``rig_code``: for the rig model, the rig the proposal is for (the incumbent's rig).
    ``posterior``: the cached posterior's class for the incumbent (the twin prior's
    ``PriorPosterior``, whose incumbent ignores the twin's points); None: ``CachedPosterior``.
    """
    if not pending:
        return acqf
    from orchestrator.optimiser.design import SAME_SETTING_RTOL

    if observed_model is not None:
        _observed_incumbent(acqf, observed_model, rig_code, posterior)
    x = torch.as_tensor(unit(space, pending))
    return ExcludingPending(acqf, x, SAME_SETTING_RTOL)


def _observed_incumbent(
    acqf: AcquisitionFunction,
    observed_model: SingleTaskGP,
    rig_code: float | None,
    posterior: type[CachedPosterior] | None = None,
) -> None:
    from orchestrator.optimiser.acquisitions._incumbent import incumbent
    from orchestrator.optimiser.predictive import CachedPosterior

    cls = CachedPosterior if posterior is None else posterior

    best: Tensor | None = None
    for part in (acqf, getattr(acqf, "log_ei", None)):  # LogEI, or EI per second's LogEI
        current = getattr(part, "best_f", None)
        if part is not None and isinstance(current, Tensor):
            if best is None:
                best = incumbent(cls(observed_model, rig_code=rig_code))
            part.best_f = best.to(current)


def unit(space: SearchSpace, settings: Sequence[Setting]) -> NDArray[np.float64]:
    """Settings as ``(n, 2)`` unit-box points (the model's inputs)."""
    xs = [[s.frequency_hz, s.amplitude_deg] for s in settings]
    return np.asarray(space.to_unit(np.asarray(xs, dtype=np.float64).reshape(-1, 2)))
