"""The Bayesian optimiser: search space, designs and the GP proposer.

``SearchSpace``, ``Setting`` and the designs import without torch; ``Proposer``,
``Observation``, ``Proposal`` and ``SearchExhausted`` load torch and BoTorch on first use, so
a CLI command can import this package at module level cheaply.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from orchestrator.optimiser.design import grid_design
from orchestrator.optimiser.space import (
    ABANDON_RADIUS,
    AbandonedRegion,
    Choice,
    Range,
    SearchSpace,
    Setting,
)

if TYPE_CHECKING:
    from orchestrator.optimiser.proposer import (
        Observation,
        Proposal,
        Proposer,
        SearchExhausted,
    )

_LAZY = ("Observation", "Proposal", "Proposer", "SearchExhausted")

__all__ = [
    "ABANDON_RADIUS",
    "AbandonedRegion",
    "Choice",
    "Observation",
    "Proposal",
    "Proposer",
    "Range",
    "SearchExhausted",
    "SearchSpace",
    "Setting",
    "grid_design",
]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        from orchestrator.optimiser import proposer

        return getattr(proposer, name)
    raise AttributeError(f"module 'orchestrator.optimiser' has no attribute {name!r}")
