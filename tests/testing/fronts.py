"""Pareto fronts as independent truth: the twin's noiseless metrics on a dense sweep, the
non-dominated points by pairwise comparison, and distances and 2-D hypervolumes computed
here with numpy alone (no BoTorch: the code under test uses BoTorch's)."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

# Short waves at a low rate: the twin's noiseless metrics within 1e-3 of the default
# (3 warm-up and 6 measured cycles at 1 kHz) at a fifth of the cost.
FAST = {"warmup_cycles": 1, "measured_cycles": 3, "sample_rate_hz": 200.0}


def twin_truth(
    material: str, settings: Sequence[tuple[float, float]], keys: Sequence[str]
) -> NDArray[np.float64]:
    """``(n, len(keys))``: the twin's noiseless metrics (``true_metrics``) at (Hz, deg)."""
    from drivers.sim.twin import Twin

    twin = Twin.from_preset(material)
    rows = []
    for f_hz, a_deg in settings:
        m = twin.true_metrics(f_hz, math.radians(a_deg), **FAST)
        rows.append([m[k] for k in keys])
    return np.array(rows, dtype=np.float64)


def wave_truth(
    material: str, waves: Sequence[tuple[float, float, str, float]], key: str
) -> NDArray[np.float64]:
    """``(n,)``: the twin's noiseless ``key`` (a ``GroundTruth`` field: ``twi``,
    ``thrust_mean_n``, ...) of each wave (Hz, deg, shape, rise fraction) played from rest,
    ``FAST``'s cycles and rate."""
    from drivers.sim.twin import Twin
    from drivers.waveform import Waveform

    twin = Twin.from_preset(material)
    out = []
    for f_hz, a_deg, shape, rise in waves:
        wave = Waveform(
            f_hz,
            math.radians(a_deg),
            warmup_cycles=int(FAST["warmup_cycles"]),
            measured_cycles=int(FAST["measured_cycles"]),
            shape=shape,
            rise_fraction=rise,
        )
        truth = twin.run_waveform(wave, FAST["sample_rate_hz"]).truth
        out.append(float(getattr(truth, key)))
    return np.array(out, dtype=np.float64)


def non_dominated(y: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Rows of ``y`` (maximised) that no other row dominates."""
    keep = np.ones(len(y), dtype=bool)
    for i in range(len(y)):
        others = np.delete(y, i, axis=0)
        dominated = np.all(others >= y[i], axis=1) & np.any(others > y[i], axis=1)
        keep[i] = not dominated.any()
    return keep


def distance_to_front(
    points: NDArray[np.float64], front: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Each 2-D point's distance to the piecewise-linear front through ``front``'s points
    (sorted by the first objective)."""
    f = front[np.argsort(front[:, 0])]
    out = []
    for p in points:
        best = float(np.min(np.linalg.norm(f - p, axis=1)))
        for a, b in itertools.pairwise(f):
            d = b - a
            t = float(np.clip(np.dot(p - a, d) / max(float(np.dot(d, d)), 1e-300), 0.0, 1.0))
            best = min(best, float(np.linalg.norm(a + t * d - p)))
        out.append(best)
    return np.array(out)


def hypervolume_2d(points: NDArray[np.float64], ref: NDArray[np.float64]) -> float:
    """The area (maximisation) dominated by ``points`` and bounded below by ``ref``."""
    p = points[np.all(points > ref, axis=1)]
    if len(p) == 0:
        return 0.0
    p = p[np.argsort(-p[:, 0])]
    area, top = 0.0, float(ref[1])
    for x, y in p:
        if y > top:
            area += (x - ref[0]) * (y - top)
            top = y
    return area
