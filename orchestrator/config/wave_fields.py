"""The campaign file's search over the wave beyond (f, A): ``search_space.offset_deg``,
``shape``, ``rise_fraction`` and ``linear_constraints`` (their pydantic types), and the
torch-free :class:`~orchestrator.optimiser.wave_space.WaveSpace` they describe.

Each field is left out of the dump when absent, so a file without them keeps its config
hash and means what it always meant (the (f, A) proposer, the protocol's wave).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Annotated, Literal

from pydantic import Field

if TYPE_CHECKING:
    from orchestrator.optimiser.space import SearchSpace
    from orchestrator.optimiser.wave_space import WaveSpace

ShapeName = Literal["triangle", "sine", "asymmetric"]
# ``[low, high]``: a searched range; a plain number: a fixed value.
Pair = Annotated[list[float], Field(min_length=2, max_length=2)]
ShapeList = Annotated[list[ShapeName], Field(min_length=1, max_length=3)]
ConstraintText = Annotated[str, Field(min_length=1, max_length=500)]

WAVE_FIELDS: tuple[str, ...] = ("offset_deg", "shape", "rise_fraction", "linear_constraints")


def as_range(value: float | list[float] | None, default: float) -> tuple[float, float]:
    """``(low, high)`` of a fixed value or a ``[low, high]`` pair (``default`` when absent)."""
    if value is None:
        return (default, default)
    if isinstance(value, list):
        return (float(value[0]), float(value[1]))
    return (float(value), float(value))


def as_shapes(value: str | Sequence[str] | None) -> tuple[str, ...]:
    if value is None:
        return ("triangle",)
    return (value,) if isinstance(value, str) else tuple(value)


def wave_space(
    base: SearchSpace,
    offset: float | list[float] | None,
    shape: str | Sequence[str] | None,
    rise: float | list[float] | None,
    constraints: list[str] | None,
    protocol_offset_deg: float,
    max_excursion_deg: float,
) -> WaveSpace:
    """The space the fields describe (ValueError naming what is wrong)."""
    from orchestrator.optimiser.linear_constraints import parse_all
    from orchestrator.optimiser.space import Range
    from orchestrator.optimiser.wave_space import VARIABLES, WaveSpace

    return WaveSpace(
        base,
        Range(*as_range(offset, protocol_offset_deg)),
        as_shapes(shape),
        Range(*as_range(rise, 0.5)),
        parse_all(constraints or [], VARIABLES),
        max_excursion_deg=max_excursion_deg,
    )
