"""The search space: frequency and amplitude, each a range or a set, plus the rig's known limits.

Units are the user's edge units (Hz, degrees) because that is what a campaign file and the
trial table speak; ``Setting.amplitude_rad`` gives SI for the rig. Feasibility is decided
here, once: the servo's angular speed ``4 * A * f`` may not exceed ``max_speed_deg_s``, as
the rig's guard computes it on the float32 values the wire carries
(``drivers.limits.speed_within_limit``, the very test the driver makes), and
no setting inside an abandoned region (or within ``ABANDON_RADIUS`` of an abandoned point,
measured in the unit box) is ever proposed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from drivers.limits import speed_within_limit

# Distance, in the unit box of the search space (each axis scaled by its range), inside which a
# setting counts as "the same place" as an abandoned point. 0.05 is 5 % of each axis: on the
# paper's Dragon Skin range (0.1 to 1.5 f/f0) that is about 0.22 Hz, and 1.25 deg of 5..30 deg.
ABANDON_RADIUS = 0.05


def _finite(name: str, value: object) -> float:
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(x):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return x


@dataclass(frozen=True)
class Range:
    """A continuous interval ``[low, high]`` (``low == high`` pins the parameter)."""

    low: float
    high: float

    def __post_init__(self) -> None:
        _finite("Range.low", self.low)
        _finite("Range.high", self.high)
        if self.high < self.low:
            raise ValueError(f"Range.high ({self.high}) must be >= Range.low ({self.low})")

    @property
    def bounds(self) -> tuple[float, float]:
        return (float(self.low), float(self.high))


@dataclass(frozen=True)
class Choice:
    """A finite set of allowed values, kept sorted and without duplicates."""

    values: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.values) == 0:
            raise ValueError("Choice.values must not be empty")
        vals = tuple(sorted({_finite("Choice.values[]", v) for v in self.values}))
        object.__setattr__(self, "values", vals)

    @property
    def bounds(self) -> tuple[float, float]:
        return (self.values[0], self.values[-1])


Dimension = Range | Choice


@dataclass(frozen=True)
class Setting:
    """One point to try: frequency in Hz and amplitude in degrees (the user's units).

    ``offset_deg``, ``shape`` and ``rise_fraction`` are set only by a search over the wave
    (orchestrator/optimiser/wave_space.py); None is the protocol's wave, as before them.
    """

    frequency_hz: float
    amplitude_deg: float
    offset_deg: float | None = None
    shape: str | None = None
    rise_fraction: float | None = None

    def __post_init__(self) -> None:
        f = _finite("Setting.frequency_hz", self.frequency_hz)
        a = _finite("Setting.amplitude_deg", self.amplitude_deg)
        if f <= 0:
            raise ValueError(f"Setting.frequency_hz must be > 0, got {f}")
        if a < 0:
            raise ValueError(f"Setting.amplitude_deg must be >= 0, got {a}")
        object.__setattr__(self, "frequency_hz", f)
        object.__setattr__(self, "amplitude_deg", a)
        if self.offset_deg is not None:
            object.__setattr__(self, "offset_deg", _finite("Setting.offset_deg", self.offset_deg))
        if self.rise_fraction is not None:
            r = _finite("Setting.rise_fraction", self.rise_fraction)
            if not 0.0 < r < 1.0:
                raise ValueError(f"Setting.rise_fraction must be in (0, 1), got {r}")
            object.__setattr__(self, "rise_fraction", r)
        if self.shape is not None and self.shape not in ("triangle", "sine", "asymmetric"):
            raise ValueError(
                f"Setting.shape must be triangle, sine or asymmetric, got {self.shape!r}"
            )

    def wave_fields(self) -> dict[str, Any]:
        """The wave's own fields that are set (empty for an (f, A) setting)."""
        names = ("offset_deg", "shape", "rise_fraction")
        return {n: getattr(self, n) for n in names if getattr(self, n) is not None}

    @property
    def amplitude_rad(self) -> float:
        return math.radians(self.amplitude_deg)

    def ratio(self, f0_hz: float) -> float:
        """Frequency as a fraction of the natural bending frequency ``f0_hz``."""
        return self.frequency_hz / f0_hz

    def speed_deg_s(self) -> float:
        """Peak servo angular speed of the triangular wave, ``4 * A * f``."""
        return 4.0 * self.amplitude_deg * self.frequency_hz


@dataclass(frozen=True)
class AbandonedRegion:
    """A box of settings never to propose (both bounds inclusive, Hz and degrees)."""

    frequency_hz: tuple[float, float]
    amplitude_deg: tuple[float, float]

    def contains(self, f: NDArray[np.float64], a: NDArray[np.float64]) -> NDArray[np.bool_]:
        (f0, f1), (a0, a1) = self.frequency_hz, self.amplitude_deg
        return (f >= f0) & (f <= f1) & (a >= a0) & (a <= a1)


@dataclass(frozen=True)
class SearchSpace:
    """Frequency (Hz) by amplitude (deg), with the servo speed limit and abandoned settings."""

    frequency_hz: Dimension
    amplitude_deg: Dimension
    max_speed_deg_s: float | None = None
    abandoned_points: tuple[Setting, ...] = ()
    abandoned_regions: tuple[AbandonedRegion, ...] = ()
    f0_hz: float | None = None
    abandon_radius: float = ABANDON_RADIUS
    _bounds: NDArray[np.float64] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        f_lo, f_hi = self.frequency_hz.bounds
        a_lo, a_hi = self.amplitude_deg.bounds
        if f_lo <= 0:
            raise ValueError(f"frequency must be > 0 Hz, got a lowest value of {f_lo}")
        if a_lo < 0:
            raise ValueError(f"amplitude must be >= 0 deg, got a lowest value of {a_lo}")
        if self.max_speed_deg_s is not None:
            v = _finite("max_speed_deg_s", self.max_speed_deg_s)
            if v <= 0:
                raise ValueError(f"max_speed_deg_s must be > 0, got {v}")
            if 4.0 * a_lo * f_lo > v:
                raise ValueError(
                    f"no feasible setting: even the lowest frequency {f_lo} Hz at the lowest "
                    f"amplitude {a_lo} deg needs {4 * a_lo * f_lo:.4g} deg/s > max_speed_deg_s {v}"
                )
        if self.f0_hz is not None and _finite("f0_hz", self.f0_hz) <= 0:
            raise ValueError(f"f0_hz must be > 0, got {self.f0_hz}")
        if not 0 <= self.abandon_radius < 1:
            raise ValueError(f"abandon_radius must be in [0, 1), got {self.abandon_radius}")
        object.__setattr__(
            self, "_bounds", np.array([[f_lo, a_lo], [f_hi, a_hi]], dtype=np.float64)
        )
        if not self.any_feasible():
            raise ValueError("no feasible setting: the abandoned settings cover the whole space")

    # ---------------------------------------------------------------- construction from config
    @classmethod
    def from_config(
        cls,
        frequency: Mapping[str, Any],
        amplitude: Mapping[str, Any],
        f0_hz: float | None = None,
        max_speed_deg_s: float | None = None,
        abandoned: Sequence[Mapping[str, Any]] = (),
        abandon_radius: float = ABANDON_RADIUS,
    ) -> SearchSpace:
        """Build from campaign-file dictionaries.

        ``frequency``: ``{"min", "max"}`` or ``{"values": [...]}``, with ``"unit"`` ``"hz"``
        (default) or ``"ratio"`` (f/f0, needs ``f0_hz``). ``amplitude``: the same in degrees.
        ``abandoned``: points ``{"frequency_hz", "amplitude_deg"}`` or regions
        ``{"frequency_hz": [lo, hi], "amplitude_deg": [lo, hi]}``.
        """
        unit = str(frequency.get("unit", "hz")).lower()
        if unit not in ("hz", "ratio"):
            raise ValueError(f"frequency.unit must be 'hz' or 'ratio', got {unit!r}")
        if unit == "ratio" and f0_hz is None:
            raise ValueError("frequency.unit 'ratio' needs f0_hz (the natural bending frequency)")
        scale = float(f0_hz) if unit == "ratio" else 1.0  # type: ignore[arg-type]
        a_unit = str(amplitude.get("unit", "deg")).lower()
        if a_unit not in ("deg", "degrees"):
            raise ValueError(f"amplitude.unit must be 'deg', got {a_unit!r}")
        points: list[Setting] = []
        regions: list[AbandonedRegion] = []
        for i, item in enumerate(abandoned):
            f, a = item.get("frequency_hz"), item.get("amplitude_deg")
            if f is None or a is None:
                raise ValueError(f"abandoned[{i}] needs frequency_hz and amplitude_deg")
            if isinstance(f, Sequence) and isinstance(a, Sequence):
                if len(f) != 2 or len(a) != 2:
                    raise ValueError(f"abandoned[{i}]: a region needs [low, high] for both axes")
                fr = (_finite(f"abandoned[{i}].frequency_hz", f[0]), _finite("", f[1]))
                ar = (_finite(f"abandoned[{i}].amplitude_deg", a[0]), _finite("", a[1]))
                if fr[1] < fr[0] or ar[1] < ar[0]:
                    raise ValueError(f"abandoned[{i}]: region bounds must be [low, high]")
                regions.append(AbandonedRegion(fr, ar))
            else:
                points.append(Setting(f, a))  # type: ignore[arg-type]
        return cls(
            frequency_hz=_dimension("frequency", frequency, scale),
            amplitude_deg=_dimension("amplitude", amplitude, 1.0),
            max_speed_deg_s=max_speed_deg_s,
            abandoned_points=tuple(points),
            abandoned_regions=tuple(regions),
            f0_hz=f0_hz,
            abandon_radius=abandon_radius,
        )

    # ---------------------------------------------------------------- geometry
    @property
    def bounds(self) -> NDArray[np.float64]:
        """``[[f_low, a_low], [f_high, a_high]]`` in Hz and degrees."""
        return self._bounds.copy()

    @property
    def is_discrete(self) -> bool:
        return isinstance(self.frequency_hz, Choice) and isinstance(self.amplitude_deg, Choice)

    def to_unit(self, x: ArrayLike) -> NDArray[np.float64]:
        """Map ``(..., 2)`` settings to the unit box; a pinned axis maps to 0.5."""
        x = np.asarray(x, dtype=np.float64)
        lo, hi = self._bounds
        span = hi - lo
        safe = np.where(span > 0, span, 1.0)
        return np.where(span > 0, (x - lo) / safe, 0.5)

    def max_frequency_hz(self, amplitude_deg: ArrayLike) -> NDArray[np.float64]:
        """The highest frequency allowed at each amplitude (space bound and speed limit)."""
        a = np.asarray(amplitude_deg, dtype=np.float64)
        f_hi = self._bounds[1, 0]
        if self.max_speed_deg_s is None:
            return np.full_like(a, f_hi)
        with np.errstate(divide="ignore"):
            limit = np.where(a > 0, self.max_speed_deg_s / (4.0 * np.maximum(a, 1e-300)), np.inf)
        return np.minimum(f_hi, limit)

    def max_amplitude_deg(self, frequency_hz: ArrayLike) -> NDArray[np.float64]:
        """The highest amplitude allowed at each frequency (space bound and speed limit)."""
        f = np.asarray(frequency_hz, dtype=np.float64)
        a_hi = self._bounds[1, 1]
        if self.max_speed_deg_s is None:
            return np.full_like(f, a_hi)
        return np.minimum(a_hi, self.max_speed_deg_s / (4.0 * f))

    def feasible(
        self, x: ArrayLike, abandoned: Sequence[Setting] = (), *, check_values: bool = True
    ) -> NDArray[np.bool_]:
        """Which of the ``(..., 2)`` settings may be proposed.

        In bounds, on a listed value for set-valued axes, within the speed limit, outside
        every abandoned region and farther than ``abandon_radius`` (unit box) from every
        abandoned point, both the space's own and the extra ``abandoned`` ones.
        """
        x = np.asarray(x, dtype=np.float64)
        f, a = x[..., 0], x[..., 1]
        lo, hi = self._bounds
        tol = 1e-9 * np.maximum(1.0, np.abs(hi))
        ok = (f >= lo[0] - tol[0]) & (f <= hi[0] + tol[0]) & (a >= lo[1] - tol[1])
        ok &= a <= hi[1] + tol[1]
        if check_values:
            for col, dim, t in ((f, self.frequency_hz, tol[0]), (a, self.amplitude_deg, tol[1])):
                if isinstance(dim, Choice):
                    vals = np.asarray(dim.values)
                    ok &= np.min(np.abs(col[..., None] - vals), axis=-1) <= t
        ok &= self.speed_allowed(f, a)
        for region in self.abandoned_regions:
            ok &= ~region.contains(f, a)
        pts = [*self.abandoned_points, *abandoned]
        if pts and self.abandon_radius > 0:
            centres = self.to_unit([[p.frequency_hz, p.amplitude_deg] for p in pts])
            u = self.to_unit(x)
            d2 = np.sum((u[..., None, :] - centres) ** 2, axis=-1)
            ok &= np.min(d2, axis=-1) > self.abandon_radius**2
        return ok

    def speed_allowed(self, f: ArrayLike, a: ArrayLike) -> NDArray[np.bool_]:
        """Which settings (Hz, deg) the rig's guard lets through on speed (all without a limit)."""
        if self.max_speed_deg_s is None:
            return np.ones(np.broadcast(np.asarray(f), np.asarray(a)).shape, dtype=np.bool_)
        return speed_within_limit(f, a, self.max_speed_deg_s)

    def onto_speed_limit(self, f: float, a: float) -> tuple[float, float]:
        """``(f, a)`` with its continuous axis (amplitude when frequency is a set) lowered, not
        below the space's bound, until the rig's guard accepts the speed: onto the limit,
        then down a float32 step at a time (the wire's resolution; a float64 step can leave
        the float32 image unchanged). A setting already accepted is returned unchanged."""
        v = self.max_speed_deg_s
        if v is None or bool(self.speed_allowed(f, a)):
            return f, a
        move_amplitude = isinstance(self.frequency_hz, Choice)
        x, other = (a, f) if move_amplitude else (f, a)
        lo = self._bounds[0, 1 if move_amplitude else 0]
        x = max(lo, min(x, v / (4.0 * other)))

        def ok(value: float) -> bool:
            return bool(self.speed_allowed(*((other, value) if move_amplitude else (value, other))))

        while not ok(x) and x > lo:
            x = max(lo, float(np.nextafter(np.float32(x), np.float32(-np.inf))))
        return (f, x) if move_amplitude else (x, a)

    def is_feasible(self, setting: Setting, abandoned: Sequence[Setting] = ()) -> bool:
        return bool(self.feasible([setting.frequency_hz, setting.amplitude_deg], abandoned))

    def any_feasible(self) -> bool:
        """Whether some setting survives the limits (checked on a dense grid)."""
        return bool(np.any(self.feasible(self.dense_grid(64))))

    def dense_grid(self, n: int) -> NDArray[np.float64]:
        """All combinations of ``n`` points per continuous axis (the values for a set axis)."""
        axes = []
        for dim in (self.frequency_hz, self.amplitude_deg):
            if isinstance(dim, Choice):
                axes.append(np.asarray(dim.values))
            else:
                axes.append(np.linspace(dim.low, dim.high, n if dim.high > dim.low else 1))
        ff, aa = np.meshgrid(*axes, indexing="ij")
        return np.stack([ff.ravel(), aa.ravel()], axis=-1)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able description (what the store keeps beside a campaign)."""

        def dim(d: Dimension) -> dict[str, Any]:
            if isinstance(d, Choice):
                return {"values": list(d.values)}
            return {"min": d.low, "max": d.high}

        return {
            "frequency_hz": dim(self.frequency_hz),
            "amplitude_deg": dim(self.amplitude_deg),
            "max_speed_deg_s": self.max_speed_deg_s,
            "f0_hz": self.f0_hz,
            "abandon_radius": self.abandon_radius,
            "abandoned_points": [[p.frequency_hz, p.amplitude_deg] for p in self.abandoned_points],
            "abandoned_regions": [
                [list(r.frequency_hz), list(r.amplitude_deg)] for r in self.abandoned_regions
            ],
        }


def _dimension(name: str, spec: Mapping[str, Any], scale: float) -> Dimension:
    if not isinstance(spec, Mapping):
        raise ValueError(f"{name} must be a mapping with min/max or values, got {spec!r}")
    has_range = "min" in spec or "max" in spec
    if has_range and "values" in spec:
        raise ValueError(f"{name}: give either min/max or values, not both")
    if "values" in spec:
        values = spec["values"]
        if not isinstance(values, Sequence) or isinstance(values, str) or not values:
            raise ValueError(f"{name}.values must be a non-empty list of numbers")
        vals = (_finite(f"{name}.values[{i}]", v) * scale for i, v in enumerate(values))
        return Choice(tuple(vals))
    if "min" not in spec or "max" not in spec:
        raise ValueError(f"{name} needs both min and max (or values)")
    low, high = _finite(f"{name}.min", spec["min"]), _finite(f"{name}.max", spec["max"])
    if high < low:
        raise ValueError(f"{name}.max ({high}) must be >= {name}.min ({low})")
    return Range(low * scale, high * scale)


def feasible_values(space: SearchSpace) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The values of set-valued axes that have any feasible partner on the other axis."""
    lo = space.bounds[0]
    f_vals = (
        np.asarray(space.frequency_hz.values)
        if isinstance(space.frequency_hz, Choice)
        else np.array([lo[0]])
    )
    a_vals = (
        np.asarray(space.amplitude_deg.values)
        if isinstance(space.amplitude_deg, Choice)
        else np.array([lo[1]])
    )
    if space.max_speed_deg_s is not None:
        a_min = space.bounds[0, 1] if not isinstance(space.amplitude_deg, Choice) else a_vals[0]
        f_min = space.bounds[0, 0] if not isinstance(space.frequency_hz, Choice) else f_vals[0]
        f_vals = f_vals[4 * f_vals * a_min <= space.max_speed_deg_s * (1 + 1e-12)]
        a_vals = a_vals[4 * a_vals * f_min <= space.max_speed_deg_s * (1 + 1e-12)]
    return f_vals, a_vals


def from_box(space: SearchSpace, z: ArrayLike) -> NDArray[np.float64]:
    """Map points of the unit square onto settings that respect bounds, sets and speed limit.

    The speed limit ``4 A f <= v`` is a curved boundary, so instead of rejecting candidates the
    map shrinks the frequency interval at each amplitude to ``[f_lo, min(f_hi, v / 4A)]``
    (or the amplitude interval at each frequency when frequency is the set-valued axis). Every
    point of the square is then feasible with respect to the speed limit, by construction.
    Set-valued axes pick ``values[floor(z * k)]``. Abandoned settings are not handled here.
    """
    z = np.clip(np.asarray(z, dtype=np.float64), 0.0, 1.0)
    zf, za = z[..., 0], z[..., 1]
    f_lo, a_lo = space.bounds[0]
    f_vals, a_vals = feasible_values(space)

    def pick(vals: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray[np.float64]:
        idx = np.minimum((u * len(vals)).astype(np.int64), len(vals) - 1)
        return vals[idx]

    if isinstance(space.frequency_hz, Choice):
        f = pick(f_vals, zf)
        if isinstance(space.amplitude_deg, Choice):
            a = pick(a_vals, za)
            a = np.minimum(a, _largest_at_most(a_vals, space.max_amplitude_deg(f)))
        else:
            a = a_lo + za * (np.maximum(space.max_amplitude_deg(f), a_lo) - a_lo)
    else:
        if isinstance(space.amplitude_deg, Choice):
            a = pick(a_vals, za)
        else:
            a_top = float(np.maximum(space.max_amplitude_deg(np.array(f_lo)), a_lo))
            a = a_lo + za * (a_top - a_lo)
        f = f_lo + zf * (np.maximum(space.max_frequency_hz(a), f_lo) - f_lo)
    return np.stack([f, a], axis=-1)


def _largest_at_most(vals: NDArray[np.float64], limit: NDArray[np.float64]) -> NDArray[np.float64]:
    """For each limit, the largest of the sorted ``vals`` not above it (or the smallest)."""
    idx = np.searchsorted(vals, limit * (1 + 1e-12), side="right") - 1
    return vals[np.clip(idx, 0, len(vals) - 1)]


def from_unit(space: SearchSpace, z: ArrayLike) -> NDArray[np.float64]:
    """The linear map of the unit square onto the bounding box (set axes: ``values[floor(z k)]``).

    Unlike :func:`from_box` this ignores the speed limit, so uniform ``z`` gives settings
    uniform over the box; filter them with :meth:`SearchSpace.feasible` to sample the
    feasible set uniformly.
    """
    z = np.clip(np.asarray(z, dtype=np.float64), 0.0, 1.0)
    lo, hi = space.bounds
    x = lo + z * (hi - lo)
    for i, dim in enumerate((space.frequency_hz, space.amplitude_deg)):
        if isinstance(dim, Choice):
            vals = np.asarray(dim.values)
            idx = np.minimum((z[..., i] * len(vals)).astype(np.int64), len(vals) - 1)
            x[..., i] = vals[idx]
    return x
