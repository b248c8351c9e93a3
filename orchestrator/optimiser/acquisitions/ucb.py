"""``ucb``: the upper confidence bound ``mean + sqrt(beta) * std``."""

from __future__ import annotations

from botorch.acquisition import AcquisitionFunction, UpperConfidenceBound

from orchestrator.optimiser.acquisitions._base import ModelAcquisition
from orchestrator.optimiser.predictive import CachedPosterior


class UCB(ModelAcquisition):
    """BoTorch's UpperConfidenceBound with the campaign's ``ucb_beta``; stores the bound.

    Args:
        ucb_beta: ``beta`` (>= 0; 0 is the posterior mean, pure exploitation).
    """

    name = "ucb"

    def build(
        self, model: CachedPosterior, duration_model: CachedPosterior | None = None
    ) -> AcquisitionFunction:
        """``UpperConfidenceBound(model, beta=ucb_beta)``.

        Args:
            model: the objective GP's posterior (unit-box inputs).
            duration_model: unused.

        Returns:
            The bound in the standardised outcome: ``b x 1 x d`` candidates in, ``b`` out.
        """
        return UpperConfidenceBound(model, beta=self.ucb_beta)


ACQUISITION = UCB
