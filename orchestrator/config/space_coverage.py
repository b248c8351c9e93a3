"""How much of a campaign's search space the servo speed limit removes.

The rig never plays a triangle faster than ``4 * A * f <= max_speed_deg_s``
(``rig.limits.max_speed_deg_s``); the optimiser proposes only inside that curve
(``orchestrator.optimiser.space``). A tight limit silently halves the space a user asked for,
so ``tentacle check`` and the run's start-up log say how much goes, and a limit that leaves
nothing is refused. The measure is the one the user reads the space by:

- both axes ranges: the area fraction of the ``f`` x ``A`` box above the hyperbola
  ``A f = v / 4``, in closed form (below);
- one axis a set of values: each value weighs the same, and for each the fraction of the other
  axis's range above the curve is averaged;
- both sets: the fraction of the listed settings over the limit.

Pure arithmetic (no numpy, no optimiser import), so ``check`` stays fast.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class Axis:
    """One axis of the space in Hz or degrees: a range ``[low, high]`` or listed ``values``."""

    low: float
    high: float
    values: tuple[float, ...] | None = None

    @classmethod
    def of(cls, low: float, high: float, values: Sequence[float] | None) -> Axis:
        return cls(low, high, None if values is None else tuple(values))


def _over_fraction(low: float, high: float, limit: float) -> float:
    """Fraction of ``[low, high]`` above ``limit`` (a pinned axis: all or nothing)."""
    if high <= low:
        return 1.0 if low > limit else 0.0
    return min(max((high - max(limit, low)) / (high - low), 0.0), 1.0)


def _box_area_removed(f: Axis, a: Axis, c: float) -> float:
    """Area fraction of ``[f.low, f.high] x [a.low, a.high]`` where ``A * f > c``.

    The feasible width at amplitude A is ``clip(c / A, f0, f1) - f0``: the whole width up to
    ``A = c / f1``, then ``c / A - f0`` until ``A = c / f0``, then nothing. Integrating:
    ``(f1 - f0)(l - a0) + c ln(u / l) - f0 (u - l)`` with ``l, u`` those two amplitudes
    clipped to ``[a0, a1]`` (``l > 0`` because ``c / f1 > 0``).
    """
    f0, f1, a0, a1 = f.low, f.high, a.low, a.high
    lower = min(max(c / f1, a0), a1)
    upper = min(max(c / f0, a0), a1)
    feasible = (f1 - f0) * (lower - a0) + c * math.log(upper / lower) - f0 * (upper - lower)
    return 1.0 - feasible / ((f1 - f0) * (a1 - a0))


def speed_limit_removed_fraction(
    frequency_hz: Axis, amplitude_deg: Axis, max_speed_deg_s: float
) -> float:
    """Fraction (0 to 1) of the search space with ``4 * A * f > max_speed_deg_s``."""
    c = max_speed_deg_s / 4.0  # the limit as A * f <= c
    f, a = frequency_hz, amplitude_deg
    if f.values is not None and a.values is not None:
        over = sum(1 for fv in f.values for av in a.values if av * fv > c)
        return over / (len(f.values) * len(a.values))
    if f.values is not None:
        return sum(_over_fraction(a.low, a.high, c / fv) for fv in f.values) / len(f.values)
    if a.values is not None:
        return sum(
            _over_fraction(f.low, f.high, c / av if av > 0 else math.inf) for av in a.values
        ) / len(a.values)
    return min(max(_box_area_removed(f, a, c), 0.0), 1.0)


def describe(
    fraction: float, max_speed_deg_s: float, field: str = "rig.limits.max_speed_deg_s"
) -> str:
    """The sentence ``check`` prints and the run logs; ``field`` names the limit's source
    (``CampaignConfig.max_speed_field``: the robot's servos' or the rig's)."""
    return (
        f"the speed limit 4*A*f <= {max_speed_deg_s:g} deg/s ({field}) "
        f"removes {100 * fraction:.1f}% of the search space"
    )
