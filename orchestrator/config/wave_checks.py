"""The rules of the search over the wave (``search_space.offset_deg``, ``shape``,
``rise_fraction``, ``linear_constraints``): each returns ``(field path, message)`` pairs,
as orchestrator/config/checks.py's rules do."""

from __future__ import annotations

from orchestrator.config.campaign import CampaignConfig
from orchestrator.config.wave_fields import WAVE_FIELDS, as_range, as_shapes

Problem = tuple[tuple[str | int, ...], str]


def wave_checks(config: CampaignConfig) -> list[Problem]:
    """Every rule of the wave's fields (none for a file without them)."""
    ss = config.search_space
    if not ss.searches_wave:
        return []
    errors = [*_offset(config), *_shape(config), *_rise(config), *_constraints(config)]
    return errors + _combinations(config)


def _first_field(config: CampaignConfig) -> tuple[str | int, ...]:
    name = next(n for n in WAVE_FIELDS if getattr(config.search_space, n) is not None)
    return ("search_space", name)


def _offset(config: CampaignConfig) -> list[Problem]:
    value = config.search_space.offset_deg
    if value is None:
        return []
    where = ("search_space", "offset_deg")
    if "offset_deg" in config.protocol.model_fields_set:
        return [
            (where, "give the offset in one place: search_space.offset_deg or protocol.offset_deg")
        ]
    lo, hi = as_range(value, 0.0)
    lim = config.rig.limits
    if hi < lo:
        return [(where, f"expected [low, high] with high >= low, got {value}")]
    if lo < lim.min_offset_deg or hi > lim.max_offset_deg:
        return [
            (
                where,
                f"[{lo:g}, {hi:g}] deg reaches outside rig.limits offset range "
                f"[{lim.min_offset_deg:g}, {lim.max_offset_deg:g}] deg",
            )
        ]
    return []


def _shape(config: CampaignConfig) -> list[Problem]:
    shapes = as_shapes(config.search_space.shape)
    if len(set(shapes)) != len(shapes):
        return [(("search_space", "shape"), f"shapes must be distinct, got {list(shapes)}")]
    return []


def _rise(config: CampaignConfig) -> list[Problem]:
    value = config.search_space.rise_fraction
    if value is None:
        return []
    where = ("search_space", "rise_fraction")
    if "asymmetric" not in as_shapes(config.search_space.shape):
        return [
            (
                where,
                "the rise fraction is the asymmetric wave's: add asymmetric to "
                "search_space.shape or leave rise_fraction out",
            )
        ]
    lo, hi = as_range(value, 0.5)
    if not 0.0 < lo <= hi < 1.0:
        return [(where, f"expected values in (0, 1) with high >= low, got {value}")]
    return []


def _constraints(config: CampaignConfig) -> list[Problem]:
    from orchestrator.optimiser.linear_constraints import ConstraintSyntaxError, parse
    from orchestrator.optimiser.wave_space import VARIABLES

    errors: list[Problem] = []
    for i, text in enumerate(config.search_space.linear_constraints or []):
        try:
            parse(text, VARIABLES)
        except ConstraintSyntaxError as exc:
            errors.append((("search_space", "linear_constraints", i), str(exc)))
    return errors


def _combinations(config: CampaignConfig) -> list[Problem]:
    """What the wave proposer does not do: refused, naming the field that asks for it."""
    why = "the search over the wave (search_space.{}) "
    first = _first_field(config)
    said = why.format(first[1])
    out: list[Problem] = []
    opt = config.optimiser
    if config.has_outcomes:
        field = "objectives" if config.objectives is not None else "constraints"
        out.append(((field,), said + "takes one objective and no outcome constraints"))
    if "acquisition" in opt.model_fields_set and opt.acquisition != "log_ei":
        out.append(
            (("optimiser", "acquisition"), said + "proposes with log_ei: leave acquisition out")
        )
    if opt.prior is not None:
        out.append((("optimiser", "prior"), said + "takes no twin prior"))
    if config.rigs.differ:
        out.append((("rigs", "differ"), said + "has no rig input"))
    if config.search_space.abandoned:
        out.append((("search_space", "abandoned"), said + "takes no abandoned regions"))
    if config.robot is not None:  # the robot's offset is the controller's, its limit its own
        out.append((("robot",), said + "is for the tank rig, not the robot"))
    return out
