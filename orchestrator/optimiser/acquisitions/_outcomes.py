"""What an acquisition over several outcomes provides (several objectives, constraints).

Such an acquisition models each outcome with its own GP (a BoTorch ``ModelListGP``: the
objectives first, maximised, then each constrained metric) and is Monte-Carlo: pending
settings enter as BoTorch's ``X_pending``. The outcome proposer
(orchestrator/optimiser/outcome_proposer.py) builds it; the one-objective proposer cannot.
"""

from __future__ import annotations

from abc import abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

from orchestrator.optimiser.acquisitions._base import ModelAcquisition

if TYPE_CHECKING:
    from botorch.acquisition import AcquisitionFunction
    from botorch.models import ModelListGP
    from botorch.sampling import MCSampler
    from torch import Tensor

    from orchestrator.optimiser.predictive import CachedPosterior


@dataclass(frozen=True)
class OutcomeProblem:
    """The fitted outcomes and what the acquisition is asked.

    Attributes:
        model: one GP per outcome on unit-box inputs: ``n_objectives`` objectives (each to
            be maximised: a minimised one enters negated), then the constrained metrics.
        x_baseline: ``n x 2`` unit-box settings of the completed trials.
        n_objectives: how many of the model's outcomes are objectives (1 to 4).
        constraints: BoTorch constraint callables, ``sample_shape x b x q x m`` samples in,
            ``sample_shape x b x q`` out, feasible where ``<= 0``.
        ref_point: the hypervolume's reference point (``n_objectives``, maximisation
            sense); None with one objective.
        x_pending: ``p x 2`` unit-box settings running on other rigs, or None.
        sampler: the seeded quasi-Monte-Carlo sampler.
    """

    model: ModelListGP
    x_baseline: Tensor
    n_objectives: int
    constraints: Sequence[Callable[[Tensor], Tensor]]
    ref_point: Tensor | None
    x_pending: Tensor | None
    sampler: MCSampler


class OutcomeAcquisition(ModelAcquisition):
    """A model acquisition over several outcomes; built by :meth:`build_outcomes`."""

    several_outcomes: ClassVar[bool] = True
    min_objectives: ClassVar[int] = 1
    max_objectives: ClassVar[int] = 4

    def build(
        self, model: CachedPosterior, duration_model: CachedPosterior | None = None
    ) -> AcquisitionFunction:
        """Refused: this acquisition needs every outcome's model (``build_outcomes``)."""
        raise TypeError(
            f"acquisition {self.name!r} models several outcomes: run it through the outcome "
            "proposer (a campaign with objectives: or constraints:)"
        )

    @abstractmethod
    def build_outcomes(self, problem: OutcomeProblem) -> AcquisitionFunction:
        """The acquisition to *maximise*.

        Args:
            problem: the fitted outcomes, baseline, constraints and pending settings.

        Returns:
            A BoTorch acquisition function taking a ``b x 1 x 2`` tensor of unit-box
            candidates and returning ``b`` values.
        """
