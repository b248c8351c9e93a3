"""The search over the wave of a campaign: its space checked before anything runs, and its
proposer (orchestrator/optimiser/wave_proposer.py)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

from orchestrator.errors import UserInputError

if TYPE_CHECKING:
    from orchestrator.config import CampaignConfig
    from orchestrator.optimiser.space import SearchSpace
    from orchestrator.optimiser.wave_proposer import WaveProposer
    from orchestrator.optimiser.wave_space import WaveSpace

# Points of the scrambled Sobol sequence a space must have one feasible wave among.
FEASIBILITY_POINTS = 4096


def build_wave_space(config: CampaignConfig, base: SearchSpace) -> WaveSpace:
    """The campaign's wave space over its (f, A) space ``base`` (no torch); ValueError naming
    what is wrong."""
    from orchestrator.config.wave_fields import wave_space

    ss = config.search_space
    return wave_space(
        base,
        ss.offset_deg,
        ss.shape,
        ss.rise_fraction,
        ss.linear_constraints,
        config.protocol.offset_deg,
        math.degrees(config.rig.limits.to_safety_limits().max_excursion_rad),
    )


def check_wave_space(
    config: CampaignConfig, where: str, base: SearchSpace, line_of: Callable[..., str]
) -> None:
    """Refuse a wave space with no wave the rig would play (exit 2, nothing run);
    ``line_of(config, path)`` is ``:LINE`` of a field in the file."""
    from orchestrator.config.wave_fields import WAVE_FIELDS
    from orchestrator.optimiser.wave_space import feasible_candidates

    ss = config.search_space
    name = next(n for n in WAVE_FIELDS if getattr(ss, n) is not None)
    if ss.linear_constraints:
        name = "linear_constraints"
    line = line_of(config, ("search_space", name))
    try:
        space = build_wave_space(config, base)
    except ValueError as exc:
        raise UserInputError(f"{where}{line}: search_space.{name}: {exc}") from None
    if len(feasible_candidates(space, 0, FEASIBILITY_POINTS)[0]) == 0:
        raise UserInputError(
            f"{where}{line}: search_space.{name}: no wave of the space meets the speed limit "
            f"of its shape ({config.rig.limits.max_speed_deg_s:g} deg/s), the |offset| + A "
            f"excursion and every linear constraint ({FEASIBILITY_POINTS} points tried)"
        )


def build_wave_proposer(config: CampaignConfig, base: SearchSpace) -> WaveProposer:
    from orchestrator.optimiser.wave_proposer import WaveProposer

    opt = config.optimiser
    return WaveProposer(
        build_wave_space(config, base),
        initial_design=opt.initial_design,
        seed=opt.seed,
        maximize=config.objective.direction == "maximize",
        protocol_offset_deg=config.protocol.offset_deg,
    )
