"""``qlognehvi``: log noisy expected hypervolume improvement, for two or more objectives."""

from __future__ import annotations

from botorch.acquisition import AcquisitionFunction
from botorch.acquisition.multi_objective.logei import qLogNoisyExpectedHypervolumeImprovement
from botorch.acquisition.multi_objective.objective import IdentityMCMultiOutputObjective

from orchestrator.optimiser.acquisitions._outcomes import OutcomeAcquisition, OutcomeProblem


class QLogNEHVI(OutcomeAcquisition):
    """BoTorch's ``qLogNoisyExpectedHypervolumeImprovement`` (Daulton et al. 2021; Ament et
    al. 2023): the expected growth of the hypervolume dominated by the (noisy, integrated
    over the posterior) Pareto front of the completed trials, in log space, with outcome
    constraints as feasibility weights and pending settings as ``X_pending``.

    Args:
        ucb_beta: unused.
    """

    name = "qlognehvi"
    min_objectives = 2

    def build_outcomes(self, problem: OutcomeProblem) -> AcquisitionFunction:
        """``qLogNEHVI`` over the first ``n_objectives`` outcomes.

        Args:
            problem: the outcome GPs, the completed settings (``n x 2``), the reference point
                (``n_objectives``), constraints, pending settings (``p x 2``) and sampler.

        Returns:
            log NEHVI: a ``b x 1 x 2`` tensor of candidates in, ``b`` values out.
        """
        assert problem.ref_point is not None
        objective = IdentityMCMultiOutputObjective(outcomes=list(range(problem.n_objectives)))
        return qLogNoisyExpectedHypervolumeImprovement(
            model=problem.model,
            ref_point=problem.ref_point.tolist(),
            X_baseline=problem.x_baseline,
            sampler=problem.sampler,
            objective=objective,
            constraints=list(problem.constraints) or None,
            X_pending=problem.x_pending,
            prune_baseline=True,
            cache_root=False,
        )


ACQUISITION = QLogNEHVI
