"""``ei_per_second_plus``: bayesopt's expected-improvement-per-second-plus."""

from __future__ import annotations

from botorch.acquisition import AcquisitionFunction, LogExpectedImprovement
from torch import Tensor

from orchestrator.optimiser.acquisitions._base import ModelAcquisition
from orchestrator.optimiser.acquisitions._incumbent import incumbent
from orchestrator.optimiser.predictive import CachedPosterior


class LogEIPerSecond(AcquisitionFunction):
    """log(EI(x) / T(x)) with ``T = exp(mean of a GP on log duration)`` (bayesopt's EI/s).

    Args:
        model: the objective GP's posterior.
        best_f: the EI incumbent (a 0-d tensor, outcome units).
        duration_model: the GP on log trial duration (same inputs as ``model``).
    """

    def __init__(
        self, model: CachedPosterior, best_f: Tensor, duration_model: CachedPosterior
    ) -> None:
        super().__init__(model)
        self.log_ei = LogExpectedImprovement(model, best_f=best_f)
        self.duration_model = duration_model

    def forward(self, X: Tensor) -> Tensor:
        """``b x 1 x d`` candidates in, ``b`` values of log EI minus log duration out."""
        log_t = self.duration_model.posterior(X).mean.squeeze(-1).squeeze(-1)
        return self.log_ei(X) - log_t


class EIPerSecondPlus(ModelAcquisition):
    """EI per second of trial, with ``ei_plus``'s over-exploitation rule; stores EI/s.

    The proposer fits the duration GP on the completed trials' log durations; with fewer
    than two timed trials there is none, and this is ``ei_plus``'s log EI.

    Args:
        ucb_beta: unused.
    """

    name = "ei_per_second_plus"
    fits_duration = True
    overexploit_rule = True
    reports_exp = True

    def build(
        self, model: CachedPosterior, duration_model: CachedPosterior | None = None
    ) -> AcquisitionFunction:
        """:class:`LogEIPerSecond`, or log EI without a duration model.

        Args:
            model: the objective GP's posterior (unit-box inputs).
            duration_model: the GP on log trial duration, or None.

        Returns:
            ``b x 1 x d`` candidates in, ``b`` values out.
        """
        if duration_model is None:
            return LogExpectedImprovement(model, best_f=incumbent(model))
        return LogEIPerSecond(model, incumbent(model), duration_model)


ACQUISITION = EIPerSecondPlus
