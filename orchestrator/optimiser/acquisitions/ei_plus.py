"""``ei_plus``: bayesopt's expected-improvement-plus (the default acquisition)."""

from __future__ import annotations

from botorch.acquisition import AcquisitionFunction, LogExpectedImprovement

from orchestrator.optimiser.acquisitions._base import ModelAcquisition
from orchestrator.optimiser.acquisitions._incumbent import incumbent
from orchestrator.optimiser.predictive import CachedPosterior


class EIPlus(ModelAcquisition):
    """Expected improvement over the noisy incumbent, maximised in log space, with bayesopt's
    over-exploitation rule (the proposer widens the kernel and maximises again when the
    chosen point's posterior std is below ``exploration_ratio`` noise stds); stores EI.

    Args:
        ucb_beta: unused.
    """

    name = "ei_plus"
    overexploit_rule = True
    reports_exp = True

    def build(
        self, model: CachedPosterior, duration_model: CachedPosterior | None = None
    ) -> AcquisitionFunction:
        """``LogExpectedImprovement(model, best_f=incumbent(model))``.

        Args:
            model: the objective GP's posterior (unit-box inputs).
            duration_model: unused.

        Returns:
            log EI: a ``b x 1 x d`` tensor of candidates in, ``b`` values out.
        """
        return LogExpectedImprovement(model, best_f=incumbent(model))


ACQUISITION = EIPlus
