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


@pytest.mark.slow
def test_noise_floor_study_scores_trials_against_the_twins_truth() -> None:
    # Two extra trials of a mid-range setting on the campaigns' twin and on the same twin
    # without offset drift: the shipped estimator is within the goal on each, the summary is
    # the plain statistics of the listed errors, and the variant is another sensor stream.
    import numpy as np

    from estimators.estimator import FrozenEstimator
    from orchestrator.estimator_reproduce import noise_floor_study

    rows = noise_floor_study(
        FrozenEstimator.load("dragonskin-affine"),
        "dragonskin",
        settings=((0.6, 20.0),),
        trials=(100, 101),
        variants={"no drift": {"pressure_drift_kpa": 0.0}},
        variant_setting=(0.6, 20.0),
    )
    assert [r["twin"] for r in rows] == ["twin as shipped", "no drift"]
    for r in rows:
        e = np.asarray(r["errors_pct"])
        assert r["n_trials"] == 2 and np.all(np.abs(e) <= 5.0)
        assert r["mean_pct"] == pytest.approx(e.mean())
        assert r["sd_pct"] == pytest.approx(e.std(ddof=1))
        assert r["worst_pct"] == e[np.argmax(np.abs(e))]
        assert r["within_goal"] == 2
    assert rows[0]["errors_pct"] != rows[1]["errors_pct"]
