"""``qlognehvi``: log noisy expected hypervolume improvement, for two or more objectives."""

from __future__ import annotations

from botorch.acquisition import AcquisitionFunction
from botorch.acquisition.multi_objective import logei
from botorch.acquisition.multi_objective.logei import qLogNoisyExpectedHypervolumeImprovement
from botorch.acquisition.multi_objective.objective import IdentityMCMultiOutputObjective

from orchestrator.optimiser.acquisitions._outcomes import OutcomeAcquisition, OutcomeProblem

# BoTorch 0.18 JIT-compiles a fused C++ kernel (gcc, ninja) the first time a qLogNEHVI is built,
# under a torch FileBaton lock it then waits on with no deadline: a process killed while
# compiling (a campaign stopped mid-trial) leaves the lock, and every later campaign on the
# machine hangs at its first proposal. It would also make the proposal depend on whether this
# machine has a compiler. The pure-PyTorch path computes the same value: never try the load.
logei._load_attempted = True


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
