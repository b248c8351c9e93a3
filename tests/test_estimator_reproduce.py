"""The steady-triangle training recipe: what it commands, checked against the triangle's
closed form (peak = amplitude, speed = 4 A f, whole cycles from rest to rest)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from orchestrator.estimator_reproduce import (
    MAX_SPEED_DEG_S,
    STEADY_RECIPES,
    STEADY_SEGMENT_MIN_S,
    SteadyRecipe,
    steady_command,
)


@pytest.mark.parametrize("recipe", STEADY_RECIPES, ids=lambda r: r.name)
def test_steady_command_is_whole_triangles_in_the_recipes_region(recipe: SteadyRecipe) -> None:
    fs, f0 = 1000.0, 3.2
    cmd, settings = steady_command(
        f0, 60.0, fs, np.random.default_rng(5), recipe.ratio_range, recipe.amplitude_range_deg
    )
    assert cmd.shape == (60_000,) and len(settings) >= 3
    start = 0
    for k, (f, a) in enumerate(settings):
        assert recipe.ratio_range[0] * f0 <= f <= recipe.ratio_range[1] * f0
        lo, hi = np.deg2rad(recipe.amplitude_range_deg)
        assert lo <= a <= hi
        # The rig's speed limit (4 A f) holds for every segment, also in the fast recipe.
        assert 4 * math.degrees(a) * f <= MAX_SPEED_DEG_S * (1 + 1e-12)
        cycles = max(8, math.ceil(STEADY_SEGMENT_MIN_S * f))
        n = min(cmd.size - start, round(cycles / f * fs))
        seg = cmd[start : start + n]
        assert seg[0] == 0.0  # every segment starts at rest: the path is continuous
        assert abs(np.max(np.abs(seg)) - a) <= 4 * a * f / fs  # peak within one sample
        speed = np.abs(np.diff(seg)) * fs
        # Away from the turning points the shaft moves at the triangle's constant 4 A f.
        assert np.allclose(np.median(speed), 4 * a * f, rtol=1e-6)
        if k < len(settings) - 1:
            # Whole cycles: the last sample lies within 1.5 sample intervals of the cycle's
            # end (rounding to whole samples), so within that much travel of rest.
            assert abs(seg[-1]) <= 1.5 * 4 * a * f / fs + 1e-12
            assert n / fs >= STEADY_SEGMENT_MIN_S - 1.0 / f
        start += n
    assert start == cmd.size
