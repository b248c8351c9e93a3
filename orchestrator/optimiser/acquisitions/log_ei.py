"""``log_ei``: log expected improvement over the noisy incumbent (no over-exploitation rule)."""

from __future__ import annotations

from botorch.acquisition import AcquisitionFunction, LogExpectedImprovement

from orchestrator.optimiser.acquisitions._base import ModelAcquisition
from orchestrator.optimiser.acquisitions._incumbent import incumbent
from orchestrator.optimiser.predictive import CachedPosterior


class LogEI(ModelAcquisition):
    """BoTorch's LogExpectedImprovement (same maximiser as EI, without its vanishing
    gradients) over the best posterior mean at the observed settings; stores log EI.

    Args:
        ucb_beta: unused.
    """

    name = "log_ei"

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


ACQUISITION = LogEI
