"""The paper's Table I for one estimator on held-out recordings.

Definitions (docs/estimator.md):

- NRMSE of a coordinate = RMSE(estimate - truth) / (max - min of the truth) over all
  evaluated frames. Segment 1 and 2 are ``q1, q2`` (affine) or ``c2, c3`` (polynomial).
- Absolute tip error = Euclidean distance between the estimated and the true tip (each
  from its own model at arc length L, root frame), mean and standard deviation in mm.
- Relative tip error = mean absolute tip error / the true tip's lateral range (max - min
  of tip x, root frame) over the evaluated frames.

The truth is the label at each valid camera frame; the estimate (on the estimator clock) is
interpolated onto those frames with a cubic spline, never the other way round.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import CubicSpline

from estimators.dataset import ShapeDataset
from estimators.estimator import FrozenEstimator
from estimators.shape import tip_positions
from estimators.types import ShapeModel

SEGMENT_COLUMNS = {"affine": (0, 1), "polynomial": (1, 2)}
SEGMENT_NAMES = {"affine": ("q1", "q2"), "polynomial": ("c2", "c3")}


@dataclass(frozen=True)
class TableOne:
    """One column of Table I. Errors are fractions (0.05 = 5%) except the mm fields."""

    model: str
    n_frames: int
    nrmse_seg1: float
    nrmse_seg2: float
    abs_tip_error_mean_mm: float
    abs_tip_error_std_mm: float
    rel_tip_error: float
    tip_range_mm: float
    out_of_distribution: bool

    def to_dict(self) -> dict[str, object]:
        return asdict(self)


@dataclass(frozen=True)
class Matched:
    """Estimate and truth on the same valid camera frames of one or more recordings."""

    estimate: NDArray[np.float64]  # (m, k)
    truth: NDArray[np.float64]  # (m, k)
    out_of_distribution: bool


def match_frames(estimator: FrozenEstimator, dataset: ShapeDataset) -> Matched:
    """Run the estimator on a dataset and put its output on the dataset's valid frames."""
    pred = estimator.predict(
        dataset.sensor_t_s, dataset.pressure_kpa, dataset.sample_rate_hz, dataset.channels
    )
    truth = dataset.label_q if estimator.output_model == "affine" else dataset.label_poly_c
    t = dataset.label_t_s
    keep = dataset.label_valid & (t >= pred.t_s[0]) & (t <= pred.t_s[-1])
    if keep.sum() < 2:
        raise ValueError("dataset has fewer than 2 valid label frames inside the recording")
    est = CubicSpline(pred.t_s, pred.values, axis=0)(t[keep])
    return Matched(est, truth[keep], pred.out_of_distribution)


def table_one(estimator: FrozenEstimator, datasets: Sequence[ShapeDataset]) -> TableOne:
    """Table I pooled over the datasets (all frames of all held-out recordings)."""
    if not datasets:
        raise ValueError("datasets: need at least one test dataset")
    parts = [match_frames(estimator, d) for d in datasets]
    return table_from_frames(
        estimator.output_model,
        np.concatenate([p.estimate for p in parts]),
        np.concatenate([p.truth for p in parts]),
        float(datasets[0].length_m),
        out_of_distribution=any(p.out_of_distribution for p in parts),
    )


def table_from_frames(
    model: ShapeModel,
    estimate: NDArray[np.float64],
    truth: NDArray[np.float64],
    length_m: float,
    *,
    out_of_distribution: bool = False,
) -> TableOne:
    """Table I from matched frames: ``estimate`` and ``truth`` are (m, 2) q or (m, 3) c."""
    if model not in SEGMENT_COLUMNS:
        raise ValueError(f"model must be one of {sorted(SEGMENT_COLUMNS)}, got {model!r}")
    est = np.asarray(estimate, dtype=np.float64)
    tru = np.asarray(truth, dtype=np.float64)
    if est.shape != tru.shape or est.ndim != 2 or est.shape[0] < 2:
        raise ValueError(f"estimate {est.shape} and truth {tru.shape} must be equal (m>=2, k)")
    seg = SEGMENT_COLUMNS[model]
    rmse = np.sqrt(np.mean((est - tru) ** 2, axis=0))
    span = np.ptp(tru, axis=0)
    if np.any(span[list(seg)] <= 0):
        raise ValueError("the test labels do not move: NRMSE is undefined")
    tip_est = tip_positions(est, length_m, model=model, frame="root")
    tip_true = tip_positions(tru, length_m, model=model, frame="root")
    err = np.linalg.norm(tip_est - tip_true, axis=1)
    tip_range = float(np.ptp(tip_true[:, 0]))
    if tip_range <= 0:
        raise ValueError("the true tip does not move: relative tip error is undefined")
    return TableOne(
        model=model,
        n_frames=int(est.shape[0]),
        nrmse_seg1=float(rmse[seg[0]] / span[seg[0]]),
        nrmse_seg2=float(rmse[seg[1]] / span[seg[1]]),
        abs_tip_error_mean_mm=float(err.mean() * 1e3),
        abs_tip_error_std_mm=float(err.std() * 1e3),
        rel_tip_error=float(err.mean() / tip_range),
        tip_range_mm=tip_range * 1e3,
        out_of_distribution=out_of_distribution,
    )
