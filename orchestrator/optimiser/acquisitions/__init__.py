"""Acquisitions by name: each model acquisition is one module here, named as a campaign names it.

``MODEL_ACQUISITIONS`` is the registry: an acquisition's name is the name of its module, and
the module assigns its one :class:`ModelAcquisition` subclass to ``ACQUISITION``. The table is
torch-free, so the campaign file's validation reads the allowed names from it without loading
torch; :func:`load` imports the module (and BoTorch with it) only when a proposer needs it.

``random`` and ``grid`` (``PLAN_ACQUISITIONS``) are no classes here: they propose without a
model (a seeded draw, a list in order), so the proposer runs each as a phase of its own.

Adding an acquisition: one new module ``<name>.py`` here with its class (see ``ucb.py``), and
its name in ``MODEL_ACQUISITIONS``; tests/orchestrator/optimiser/test_acquisitions.py checks
the table and the modules agree. ``qlognehvi`` and ``qlognei`` model several outcomes
(``_outcomes.OutcomeAcquisition``): only the outcome proposer builds them.
"""

from __future__ import annotations

import importlib

from orchestrator.optimiser.acquisitions._base import ModelAcquisition

MODEL_ACQUISITIONS = ("ei_plus", "ei_per_second_plus", "log_ei", "ucb", "qlognehvi", "qlognei")
PLAN_ACQUISITIONS = ("random", "grid")
ACQUISITIONS = MODEL_ACQUISITIONS + PLAN_ACQUISITIONS


def load(name: str) -> type[ModelAcquisition]:
    """The class of the model acquisition ``name`` (imports its module, and torch)."""
    if name not in MODEL_ACQUISITIONS:
        raise ValueError(f"acquisition must be one of {MODEL_ACQUISITIONS}, got {name!r}")
    module = importlib.import_module(f"{__name__}.{name}")
    acquisition: type[ModelAcquisition] = module.ACQUISITION
    return acquisition


__all__ = [
    "ACQUISITIONS",
    "MODEL_ACQUISITIONS",
    "PLAN_ACQUISITIONS",
    "ModelAcquisition",
    "load",
]
