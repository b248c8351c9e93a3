"""``qlognei``: log noisy expected improvement of one objective under outcome constraints."""

from __future__ import annotations

from botorch.acquisition import AcquisitionFunction, qLogNoisyExpectedImprovement
from botorch.acquisition.objective import GenericMCObjective
from torch import Tensor

from orchestrator.optimiser.acquisitions._outcomes import OutcomeAcquisition, OutcomeProblem


def _first(samples: Tensor, X: Tensor | None = None) -> Tensor:
    return samples[..., 0]


class QLogNEI(OutcomeAcquisition):
    """BoTorch's ``qLogNoisyExpectedImprovement`` (Ament et al. 2023) of the objective (the
    model's first outcome) over the noisy feasible incumbent, each candidate weighted by its
    probability of meeting every constraint (the constraint callables, smoothed by a
    sigmoid); pending settings enter as ``X_pending``.

    Args:
        ucb_beta: unused.
    """

    name = "qlognei"
    max_objectives = 1

    def build_outcomes(self, problem: OutcomeProblem) -> AcquisitionFunction:
        """``qLogNEI`` of outcome 0 with ``problem.constraints``.

        Args:
            problem: the outcome GPs, the completed settings (``n x 2``), constraints,
                pending settings (``p x 2``) and sampler.

        Returns:
            log NEI: a ``b x 1 x 2`` tensor of candidates in, ``b`` values out.
        """
        return qLogNoisyExpectedImprovement(
            model=problem.model,
            X_baseline=problem.x_baseline,
            sampler=problem.sampler,
            objective=GenericMCObjective(_first),
            constraints=list(problem.constraints) or None,
            X_pending=problem.x_pending,
            prune_baseline=True,
            cache_root=False,
        )


ACQUISITION = QLogNEI
