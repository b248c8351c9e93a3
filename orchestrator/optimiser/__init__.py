"""The Bayesian optimiser: search space, designs and the GP proposer.

``SearchSpace``, ``Setting``, the designs and the value types (``Observation``, ``Proposal``,
``SearchExhausted``, in ``types.py``) import without torch; ``Proposer`` loads torch and
BoTorch on first use, so a CLI command can import this package at module level cheaply.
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
from orchestrator.optimiser.types import Observation, Proposal, SearchExhausted

if TYPE_CHECKING:
    from orchestrator.optimiser.proposer import Proposer

_LAZY = ("Proposer",)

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
