"""The Bayesian optimiser: search space, designs and the GP proposer.

``SearchSpace``, ``Setting``, the designs and the value types (``Observation``, ``Proposal``,
``SearchExhausted``, in ``types.py``) import without torch; ``Proposer`` loads torch and
BoTorch on first use, so a CLI command can import this package at module level cheaply.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from orchestrator.optimiser.design import grid_design
    from orchestrator.optimiser.proposer import Proposer
    from orchestrator.optimiser.space import (
        ABANDON_RADIUS,
        AbandonedRegion,
        Choice,
        Range,
        SearchSpace,
        Setting,
    )
    from orchestrator.optimiser.types import Observation, Proposal, SearchExhausted

# Each name is imported from its module on first use, so that importing a submodule (the
# campaign file's schema reads the acquisitions' torch-free name table) loads no numpy, and
# the proposer's torch only when a proposal is made.
_HOME = {
    "grid_design": "design",
    "Proposer": "proposer",
    **dict.fromkeys(
        ("ABANDON_RADIUS", "AbandonedRegion", "Choice", "Range", "SearchSpace", "Setting"),
        "space",
    ),
    **dict.fromkeys(("Observation", "Proposal", "SearchExhausted"), "types"),
}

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
    if name in _HOME:
        return getattr(importlib.import_module(f"{__name__}.{_HOME[name]}"), name)
    raise AttributeError(f"module 'orchestrator.optimiser' has no attribute {name!r}")
