"""Model-free designs: the seeded scrambled-Sobol initial design and fixed sweeps (grids).

No torch here: scipy's Sobol engine is seeded and gives the same points in every process.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import numpy as np
from numpy.typing import NDArray

from orchestrator.optimiser.space import Choice, Range, SearchSpace, Setting, from_box, from_unit

# Tolerance for "this observation was taken at that setting": relative to each axis' span
# (or to the value for a pinned axis). Recorded settings come back from SQLite as the same
# floats, so this only absorbs printing/rounding by hand-entered histories.
SAME_SETTING_RTOL = 1e-6


def sobol_points(seed: int, n: int, d: int = 2) -> NDArray[np.float64]:
    """The first ``n`` points of a scrambled Sobol sequence seeded by ``seed``."""
    # scipy.stats costs 0.8 s to import: only a proposal needs it, not every command that
    # imports the optimiser's types.
    from scipy.stats import qmc

    engine = qmc.Sobol(d=d, scramble=True, rng=np.random.default_rng(seed))
    m = max(1, int(np.ceil(np.log2(max(n, 1)))))
    return engine.random_base2(m)[:n]


def enumerate_feasible(
    space: SearchSpace, abandoned: Sequence[Setting] = ()
) -> NDArray[np.float64]:
    """Every feasible setting of a fully set-valued space, frequency-major, ascending."""
    grid = space.dense_grid(1)
    return grid[space.feasible(grid, abandoned)]


def design_candidates(
    space: SearchSpace, seed: int, abandoned: Sequence[Setting] = ()
) -> Iterator[Setting]:
    """Feasible settings of the initial design, in order, for one campaign seed.

    The sequence does not depend on the history except through ``abandoned`` (which only
    removes points), so the k-th design point stays put when a trial fails or is resumed.
    """
    if space.is_discrete:
        cells = enumerate_feasible(space, abandoned)
        # A seeded Sobol order over the cells: spread out like the continuous design.
        u = sobol_points(seed, max(len(cells), 1), d=1)[:, 0]
        seen: set[int] = set()
        for idx in np.minimum((u * len(cells)).astype(np.int64), len(cells) - 1):
            if int(idx) not in seen:
                seen.add(int(idx))
                yield Setting(*cells[idx])
        for idx in range(len(cells)):
            if idx not in seen:
                yield Setting(*cells[idx])
        return
    # Sobol points of the bounding box, those beyond the limits dropped: space-filling over
    # the feasible set itself. If the limits leave almost nothing, points of the warped map
    # (every point within the speed limit) follow.
    z = sobol_points(seed, 4096)
    for x in (from_unit(space, z), from_box(space, z)):
        for row in x[space.feasible(x, abandoned)]:
            yield Setting(float(row[0]), float(row[1]))


def same_setting(space: SearchSpace, a: Setting, b: Setting) -> bool:
    lo, hi = space.bounds
    span = np.where(hi - lo > 0, hi - lo, np.maximum(np.abs(hi), 1.0))
    d = np.abs(np.array([a.frequency_hz - b.frequency_hz, a.amplitude_deg - b.amplitude_deg]))
    return bool(np.all(d <= SAME_SETTING_RTOL * span))


def grid_design(space: SearchSpace, n_frequency: int = 7, n_amplitude: int = 3) -> list[Setting]:
    """A sweep over the space: amplitude-major, frequency ascending, infeasible cells dropped.

    Set-valued axes use their values; continuous axes ``n_*`` evenly spaced points including
    both ends (one point for a pinned axis). ``grid_design`` over ``frequency 1..7 Hz`` and
    ``amplitude {20}`` with ``n_frequency=7`` is the paper's static-swim sweep.
    """
    if n_frequency < 1 or n_amplitude < 1:
        raise ValueError("grid_design: n_frequency and n_amplitude must be >= 1")

    def axis(dim: Range | Choice, n: int) -> NDArray[np.float64]:
        if isinstance(dim, Choice):
            return np.asarray(dim.values)
        return np.linspace(dim.low, dim.high, n if dim.high > dim.low else 1)

    out = []
    for a in axis(space.amplitude_deg, n_amplitude):
        for f in axis(space.frequency_hz, n_frequency):
            if space.feasible([f, a]):
                out.append(Setting(float(f), float(a)))
    return out
