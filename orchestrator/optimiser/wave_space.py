"""The search space over any parameter of the wave: frequency, amplitude, offset, shape and
the asymmetric wave's rise fraction, with linear constraints between them.

Built on :class:`~orchestrator.optimiser.space.SearchSpace` (the (f, A) box, its sets, its
abandoned settings), it adds the offset (a range or a fixed value, degrees), the shapes to
choose from (a categorical of :data:`drivers.waveform.SHAPES`) and the rise fraction (a
range or a fixed value; searched only with the asymmetric wave). Feasibility is decided
here, once, as the rig decides it: the speed limit for each shape from what the device
plays (``drivers.limits.speed_within_limit`` with the shape and rise fraction), every
linear constraint of the file, and the clamp's ``|offset| + A`` excursion as two more
linear constraints. Torch-free; the proposer is wave_proposer.py.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from drivers.limits import speed_within_limit
from drivers.waveform import SHAPES
from orchestrator.optimiser.linear_constraints import (
    LinearConstraint,
    as_matrix,
    satisfied_all,
)
from orchestrator.optimiser.space import Choice, Range, SearchSpace, Setting

# The continuous variables, in the order of a point's columns (the linear constraints' names).
VARIABLES: tuple[str, ...] = ("frequency_hz", "amplitude_deg", "offset_deg", "rise_fraction")
# Relative slack of the bounds and linear constraints' test (a float's rounding, not a margin).
TOLERANCE = 1e-9


@dataclass(frozen=True)
class WaveSpace:
    """(f, A) of ``base`` by offset, shape and rise fraction, under linear constraints."""

    base: SearchSpace
    offset_deg: Range = field(default_factory=lambda: Range(0.0, 0.0))
    shapes: tuple[str, ...] = ("triangle",)
    rise_fraction: Range = field(default_factory=lambda: Range(0.5, 0.5))
    constraints: tuple[LinearConstraint, ...] = ()
    max_excursion_deg: float | None = None
    _a: NDArray[np.float64] = field(init=False, repr=False, compare=False)
    _b: NDArray[np.float64] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.shapes or len(set(self.shapes)) != len(self.shapes):
            raise ValueError(f"shape must name distinct shapes, got {list(self.shapes)}")
        for s in self.shapes:
            if s not in SHAPES:
                raise ValueError(f"unknown wave shape {s!r} (known: {', '.join(SHAPES)})")
        r = self.rise_fraction
        if not (r.low > 0.0 and r.high < 1.0):
            raise ValueError(f"rise_fraction must lie in (0, 1), got [{r.low}, {r.high}]")
        if r.high > r.low and "asymmetric" not in self.shapes:
            raise ValueError("rise_fraction is searched only with the asymmetric shape")
        rows = list(self.constraints)
        if self.max_excursion_deg is not None and self.offset_deg.high > self.offset_deg.low:
            e = float(self.max_excursion_deg)
            rows.append(LinearConstraint((("amplitude_deg", 1.0), ("offset_deg", 1.0)), e, ""))
            rows.append(LinearConstraint((("amplitude_deg", 1.0), ("offset_deg", -1.0)), e, ""))
        a, b = as_matrix(rows, VARIABLES)
        object.__setattr__(self, "_a", a)
        object.__setattr__(self, "_b", b)

    # ---------------------------------------------------------------- geometry
    @property
    def bounds(self) -> NDArray[np.float64]:
        """``(2, 4)``: the low and high of each of :data:`VARIABLES`."""
        lo, hi = self.base.bounds
        return np.array(
            [
                [lo[0], lo[1], self.offset_deg.low, self.rise_fraction.low],
                [hi[0], hi[1], self.offset_deg.high, self.rise_fraction.high],
            ]
        )

    @property
    def shape_codes(self) -> tuple[int, ...]:
        """The allowed shapes as their wire codes (the model's categorical values)."""
        return tuple(SHAPES.index(s) for s in self.shapes)

    @property
    def linear(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(A, b)``, ``A @ x <= b`` over :data:`VARIABLES`: the file's and the excursion's."""
        return self._a.copy(), self._b.copy()

    def set_axes(self) -> list[tuple[int, tuple[float, ...]]]:
        """(column, values) of the base's set-valued axes (frequency 0, amplitude 1)."""
        dims = (self.base.frequency_hz, self.base.amplitude_deg)
        return [(i, d.values) for i, d in enumerate(dims) if isinstance(d, Choice)]

    def to_unit(self, x: ArrayLike) -> NDArray[np.float64]:
        """``(..., 4)`` points to the unit box; a pinned variable maps to 0.5."""
        x = np.asarray(x, dtype=np.float64)
        lo, hi = self.bounds
        span = hi - lo
        return np.where(span > 0, (x - lo) / np.where(span > 0, span, 1.0), 0.5)

    def from_unit(self, z: ArrayLike) -> NDArray[np.float64]:
        """The unit box onto the bounding box (set axes: the nearest listed value)."""
        z = np.clip(np.asarray(z, dtype=np.float64), 0.0, 1.0)
        lo, hi = self.bounds
        x = lo + z * (hi - lo)
        for i, values in self.set_axes():
            vals = np.asarray(values)
            x[..., i] = vals[np.argmin(np.abs(x[..., i, None] - vals), axis=-1)]
        return x

    # ---------------------------------------------------------------- feasibility
    def speed_ok(self, x: ArrayLike, codes: ArrayLike) -> NDArray[np.bool_]:
        """The rig's speed guard on each point for its shape (all without a limit)."""
        x = np.atleast_2d(np.asarray(x, dtype=np.float64))
        codes = np.broadcast_to(np.asarray(codes, dtype=np.int64), x.shape[:-1])
        v = self.base.max_speed_deg_s
        if v is None:
            return np.ones(x.shape[:-1], dtype=np.bool_)
        ok = np.zeros(x.shape[:-1], dtype=np.bool_)
        for code in np.unique(codes):
            rows = codes == code
            shape = SHAPES[int(code)]
            if shape != "asymmetric":
                ok[rows] = speed_within_limit(x[rows, 0], x[rows, 1], v, shape)
                continue
            ok[rows] = [
                bool(speed_within_limit(f, a, v, shape, float(r)))
                for f, a, r in x[rows][:, [0, 1, 3]]
            ]
        return ok

    def feasible(
        self, x: ArrayLike, codes: ArrayLike, abandoned: Sequence[Setting] = ()
    ) -> NDArray[np.bool_]:
        """Which ``(n, 4)`` points with their shape codes may be proposed: in bounds, on a
        listed value, on an allowed shape, within the speed limit of their shape, every
        linear constraint held, outside the base's abandoned settings."""
        x = np.atleast_2d(np.asarray(x, dtype=np.float64))
        codes = np.broadcast_to(np.asarray(codes, dtype=np.int64), x.shape[:-1])
        lo, hi = self.bounds
        tol = TOLERANCE * np.maximum(1.0, np.abs(hi))
        ok = np.all((x >= lo - tol) & (x <= hi + tol), axis=-1)
        ok &= np.isin(codes, self.shape_codes)
        # A linear constraint reads the rise fraction a wave has: the triangle and the sine
        # rise for half their period, whatever neutral value the model keeps them at.
        played = x.copy()
        played[codes != SHAPES.index("asymmetric"), 3] = 0.5
        ok &= satisfied_all(self._a, self._b, played, TOLERANCE)
        ok &= self.base.feasible(x[:, :2], abandoned)  # sets, abandoned (its speed is implied)
        return ok & self.speed_ok(x, codes)

    @property
    def neutral_rise(self) -> float:
        """The rise fraction a shape other than the asymmetric one stands at (in the model):
        1/2 (the triangle's), or the range's end nearest it."""
        return float(np.clip(0.5, self.rise_fraction.low, self.rise_fraction.high))

    def neutral(self, x: ArrayLike, codes: ArrayLike) -> NDArray[np.float64]:
        """The points with the rise fraction of every non-asymmetric one at :attr:`neutral_rise`."""
        x = np.array(x, dtype=np.float64)
        codes = np.broadcast_to(np.asarray(codes), x.shape[:-1])
        x[codes != SHAPES.index("asymmetric"), 3] = self.neutral_rise
        return x

    def setting(self, x: ArrayLike, code: int) -> Setting:
        """A point as the setting a trial plays (the rise fraction only for the asymmetric
        wave; offset and shape always)."""
        f, a, off, r = (float(v) for v in np.asarray(x, dtype=np.float64))
        shape = SHAPES[int(code)]
        rise = r if shape == "asymmetric" else None
        return Setting(f, a, offset_deg=off, shape=shape, rise_fraction=rise)

    def point(self, s: Setting, protocol_offset_deg: float = 0.0) -> tuple[list[float], int]:
        """A setting's point and shape code (a setting without them: the protocol's wave)."""
        off = protocol_offset_deg if s.offset_deg is None else s.offset_deg
        r = self.neutral_rise if s.rise_fraction is None else s.rise_fraction
        return [s.frequency_hz, s.amplitude_deg, off, r], SHAPES.index(s.shape or "triangle")


def feasible_candidates(
    space: WaveSpace, seed: int, n: int, abandoned: Sequence[Setting] = ()
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """The feasible points of the first ``n`` of a scrambled Sobol sequence over the box and
    the shapes (the last coordinate picks the shape): ``(x (m, 4), codes (m,))``, in order."""
    from orchestrator.optimiser.design import sobol_points

    z = sobol_points(seed, n, d=5)
    k = len(space.shapes)
    codes = np.asarray(space.shape_codes)[np.minimum((z[:, 4] * k).astype(np.int64), k - 1)]
    x = space.neutral(space.from_unit(z[:, :4]), codes)
    ok = space.feasible(x, codes, abandoned)
    return x[ok], codes[ok]
