"""Speed and accuracy of the shape models and the metrics (issue 2's goals).

``.venv/bin/python -m benchmarks.bench_shape`` prints one table: for each goal the median
and the best of N wall times, the best CPU time (the least disturbed by other load on a
shared machine), the goal, and an accuracy check against an independent reference.
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable

import numpy as np
from scipy.integrate import quad

from benchmarks._table import print_table
from estimators.metrics import traveling_wave_index
from estimators.shape import affine_centerline, fit_affine

L = 0.22


def _times(fn: Callable[[], object], repeat: int) -> tuple[float, float, float]:
    """Median wall, best wall and best CPU time (s) of ``repeat`` calls, after a warm-up.

    On a shared machine the CPU time (this process's, all threads) is the fairest of the
    three: it does not count the time the scheduler gave to others.
    """
    fn()  # compiles the numba kernel (or loads it from the on-disk cache)
    walls, cpus = [], []
    for _ in range(repeat):
        c0, t0 = time.process_time(), time.perf_counter()
        fn()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return statistics.median(walls), min(walls), min(cpus)


def _quad_point(q1: float, q2: float, s: float) -> np.ndarray:
    def alpha(v: float) -> float:
        return q1 * v + 0.5 * q2 * v * v

    opts = {"epsabs": 1e-14, "epsrel": 1e-13, "limit": 400}
    x = -L * quad(lambda v: math.sin(alpha(v)), 0.0, s, **opts)[0]
    y = L * quad(lambda v: math.cos(alpha(v)), 0.0, s, **opts)[0]
    return np.array([x, y])


def main() -> None:
    rng = np.random.default_rng(0)
    rows: list[list[object]] = []

    # affine_centerline: 10,000 frames x 50 points, q in the range a tentacle reaches.
    q = rng.uniform(-4.0, 4.0, (10_000, 2))
    s = np.linspace(0.0, 1.0, 50)
    med, best, cpu = _times(lambda: affine_centerline(q, s, L), repeat=20)
    pts = affine_centerline(q, s, L)
    picks = rng.integers(0, q.shape[0], 20)
    err = max(
        float(np.max(np.abs(pts[i, j] - _quad_point(*q[i], s[j]))))
        for i in picks
        for j in (7, 31, 49)
    )
    rows.append(
        [
            "centerline 10k x 50",
            med * 1e3,
            best * 1e3,
            cpu * 1e3,
            20.0,
            f"{err / L:.1e} vs quad",
        ]
    )

    # fit_affine: 10,000 frames of 50 noisy (0.3 mm) unevenly spaced points, 3 % long body.
    q_true = rng.uniform(-3.0, 3.0, (10_000, 2))
    s_uneven = np.sort(rng.uniform(0.0, 1.0, (10_000, 48)), axis=1)
    s_uneven = np.concatenate((np.zeros((10_000, 1)), s_uneven, np.ones((10_000, 1))), axis=1)
    body = np.stack(
        [affine_centerline(q_true[i], s_uneven[i], 1.03 * L) for i in range(q_true.shape[0])]
    )
    noisy = body + rng.normal(0.0, 0.3e-3, body.shape)
    med, best, cpu = _times(lambda: fit_affine(noisy, L), repeat=3)
    rms = float(np.sqrt(np.mean((fit_affine(noisy, L) - q_true) ** 2)))
    clean_err = float(np.max(np.abs(fit_affine(body[:1000], L) - q_true[:1000])))
    rows.append(
        [
            "fit 10k frames",
            med * 1e3,
            best * 1e3,
            cpu * 1e3,
            2000.0,
            f"noisy rms {rms:.0e}, clean {clean_err:.0e} rad",
        ]
    )

    # TWI: 2,000 samples x 50 points of a traveling + standing mixture (closed form a/(a+b)).
    n_t, n_x = 2000, 50
    t = np.arange(n_t) * (10.0 / n_t)  # ten whole periods of 1 Hz
    x = np.arange(n_x) / n_x
    wt, kx = 2 * np.pi * t[:, None], 2 * np.pi * x[None]
    a, b = 1.0, 0.6
    field = a * np.cos(kx - wt) + b * np.cos(kx) * np.cos(wt)
    med, best, cpu = _times(lambda: traveling_wave_index(field), repeat=30)
    twi_err = abs(traveling_wave_index(field) - a / (a + b))
    rows.append(
        ["TWI 2000 x 50", med * 1e3, best * 1e3, cpu * 1e3, 20.0, f"{twi_err:.1e} vs a/(a+b)"]
    )

    print_table(
        "estimators.shape / estimators.metrics",
        ["case", "median wall ms", "best wall ms", "best CPU ms", "goal ms", "error"],
        rows,
    )


if __name__ == "__main__":
    main()
