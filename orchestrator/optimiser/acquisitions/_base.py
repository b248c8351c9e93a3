"""What every model acquisition provides to the proposer (torch-free until one is built)."""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, ClassVar

if TYPE_CHECKING:
    from botorch.acquisition import AcquisitionFunction

    from orchestrator.optimiser.predictive import CachedPosterior


class ModelAcquisition(ABC):
    """One acquisition of the model phase: builds the BoTorch function the proposer maximises.

    The class attributes say what else the proposer does for it: fit a second GP on the log
    trial duration (``fits_duration``), apply bayesopt's over-exploitation rule
    (``overexploit_rule``), and store ``exp`` of the maximised value (``reports_exp``: the
    function is maximised in log space, the store keeps EI itself).

    Args:
        ucb_beta: the proposer's ``ucb_beta`` (read by UCB only).
    """

    name: ClassVar[str]
    fits_duration: ClassVar[bool] = False
    overexploit_rule: ClassVar[bool] = False
    reports_exp: ClassVar[bool] = False

    def __init__(self, ucb_beta: float = 2.0) -> None:
        self.ucb_beta = ucb_beta

    @abstractmethod
    def build(
        self, model: CachedPosterior, duration_model: CachedPosterior | None = None
    ) -> AcquisitionFunction:
        """The acquisition to *maximise* on the unit-box model.

        Args:
            model: the objective GP's posterior (inputs in the unit box, standardised
                outcome; a rig model's inputs carry the rig's code).
            duration_model: the GP on log trial duration (only when ``fits_duration``; None
                with fewer than two timed trials).

        Returns:
            A BoTorch acquisition function taking a ``b x 1 x d`` tensor and returning ``b``
            values (one candidate per batch, ``d`` the model's input dimension).
        """

    def reported_value(self, raw: float) -> float:
        """What the store keeps for the maximised value ``raw``."""
        if self.reports_exp:
            return math.exp(raw) if raw > -700 else 0.0
        return raw
