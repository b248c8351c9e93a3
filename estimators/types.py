"""Value types that cross package lines: the shape over time, a trial's scores, and the
duck-typed view of a recording that the estimator and the metrics need.

``estimators`` may not import ``drivers``, so ``RecordingLike`` is a ``typing.Protocol``
with the attribute names of ``drivers.recording.Recording``; any object that has them works.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Literal, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

ShapeModel = Literal["affine", "polynomial"]
MetricFrame = Literal["root", "lab"]
ShapeSource = Literal["affine", "polynomial", "body"]
# Which field of the body the TWI decomposes: the centerline's x ("displacement"), its
# tangent angle alpha(s, t) ("angle") or its curvature ("curvature", the same in every frame).
MetricField = Literal["displacement", "angle", "curvature"]
METRIC_FIELDS: tuple[MetricField, ...] = ("displacement", "angle", "curvature")

_COORD_WIDTH = {"affine": 2, "polynomial": 3}


@runtime_checkable
class WaveformLike(Protocol):
    """What cycle selection needs of a waveform (``drivers.waveform.Waveform`` has it)."""

    @property
    def frequency_hz(self) -> float: ...
    @property
    def warmup_cycles(self) -> int: ...
    @property
    def measured_cycles(self) -> int: ...


@runtime_checkable
class RecordingLike(Protocol):
    """What the estimator and the metrics read from a recording (device clock, SI units)."""

    @property
    def t_s(self) -> NDArray[np.float64]: ...  # (n,) device time from the wave's start
    @property
    def pressure_kpa(self) -> NDArray[np.float64]: ...  # (n, k)
    @property
    def channels(self) -> tuple[str, ...]: ...
    @property
    def sample_rate_hz(self) -> float: ...
    @property
    def measured_angle_rad(self) -> NDArray[np.float64]: ...  # (n,) servo angle
    @property
    def thrust_n(self) -> NDArray[np.float64]: ...  # (n,) tared load
    @property
    def length_m(self) -> float: ...
    @property
    def waveform(self) -> WaveformLike: ...


@dataclass(frozen=True)
class ShapeSeries:
    """The tentacle's shape over time on the estimator's clock.

    ``coords`` is (m, 2) = (q1, q2) in rad for ``model="affine"``, or (m, 3) = (c1, c2, c3)
    (c1 dimensionless, c2 in 1/m, c3 in 1/m^2) for ``model="polynomial"``, always in the
    root frame; ``base_angle_rad`` (m,) is the servo angle at the same instants, which turns
    the root frame into the lab frame. ``out_of_distribution`` is the estimator's warning
    that the input left its training range; ``estimator_hash`` names the frozen weights.
    """

    t_s: NDArray[np.float64]
    model: ShapeModel
    coords: NDArray[np.float64]
    length_m: float
    base_angle_rad: NDArray[np.float64]
    out_of_distribution: bool = False
    estimator_hash: str = ""

    def __post_init__(self) -> None:
        if self.model not in _COORD_WIDTH:
            raise ValueError(
                f"ShapeSeries.model must be 'affine' or 'polynomial', got {self.model!r}"
            )
        t = np.asarray(self.t_s, dtype=np.float64)
        coords = np.asarray(self.coords, dtype=np.float64)
        base = np.asarray(self.base_angle_rad, dtype=np.float64)
        if t.ndim != 1:
            raise ValueError(f"ShapeSeries.t_s must be 1-D, got shape {t.shape}")
        m = t.shape[0]
        width = _COORD_WIDTH[self.model]
        if coords.shape != (m, width):
            raise ValueError(
                f"ShapeSeries.coords must be ({m}, {width}) for model {self.model!r}, "
                f"got {coords.shape}"
            )
        if base.shape != (m,):
            raise ValueError(f"ShapeSeries.base_angle_rad must be ({m},), got {base.shape}")
        for name, arr in (("t_s", t), ("coords", coords), ("base_angle_rad", base)):
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"ShapeSeries.{name} holds NaN or infinite values")
        if m > 1 and np.any(np.diff(t) <= 0):
            raise ValueError("ShapeSeries.t_s must be strictly increasing")
        if not (math.isfinite(self.length_m) and self.length_m > 0):
            raise ValueError(f"ShapeSeries.length_m must be > 0 m, got {self.length_m!r}")
        object.__setattr__(self, "t_s", t)
        object.__setattr__(self, "coords", coords)
        object.__setattr__(self, "base_angle_rad", base)


@dataclass(frozen=True)
class Scores:
    """A trial's scores over whole steady-state cycles.

    ``frame`` (the TWI's: "root" or "lab"), ``field`` (the TWI's: "displacement",
    "angle" or "curvature"), ``tip_frame`` (the tip range's and deflection's) and
    ``shape_source`` ("affine", "polynomial" or "body": the estimator's model coordinates,
    or the twin's full body centerline) say how the scores were taken, so scores from
    different definitions are never mixed silently. ``field`` defaults to "displacement",
    the only field before it was recorded: a stored score without it is a displacement TWI.
    """

    twi: float
    tip_deflection_rad: float
    tip_range_m: float
    thrust_mean_n: float
    thrust_std_n: float
    n_cycles: int
    frame: MetricFrame
    shape_source: ShapeSource
    tip_frame: MetricFrame
    field: MetricField = "displacement"

    def as_dict(self) -> dict[str, float | int | str]:
        """Plain JSON-ready values (for the store and ``--json`` output)."""
        return asdict(self)
