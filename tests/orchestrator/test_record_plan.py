"""A random plan's ``min_seconds`` (``tentacle rig record``): each drawn wave plays its
``cycles``, or the fewest more that last ``min_seconds``; without it, a plan draws exactly
the waves it drew before (the draw recomputed here from numpy's seeded generator)."""

from __future__ import annotations

import math

import numpy as np

from orchestrator.config.record_plan import RecordPlan

RANDOM = {"count": 30, "frequency_hz": [0.3, 5.0], "amplitude_deg": [5, 30], "seed": 1}


def _plan(**random: float) -> RecordPlan:
    return RecordPlan.model_validate({"name": "s", "random": {**RANDOM, **random}})


def test_a_plan_without_min_seconds_draws_what_it_drew_before() -> None:
    rng = np.random.default_rng(1)
    expected = []
    for _ in range(30):
        f = round(float(rng.uniform(0.3, 5.0)), 4)
        expected.append((f, round(float(rng.uniform(5, 30)), 3), 8))
    waves = _plan().all_waves()
    assert [(w.frequency_hz, w.amplitude_deg, w.cycles) for w in waves] == expected


def test_min_seconds_adds_the_fewest_cycles_that_last_it() -> None:
    plain, longer = _plan().all_waves(), _plan(min_seconds=5.0).all_waves()
    assert [w.frequency_hz for w in longer] == [w.frequency_hz for w in plain]
    for w in longer:
        assert w.cycles / w.frequency_hz >= 5.0 - 1e-9
        assert w.cycles == 8 or (w.cycles - 1) / w.frequency_hz < 5.0
        assert w.cycles == max(8, math.ceil(5.0 * w.frequency_hz - 1e-9))
    assert any(w.cycles > 8 for w in longer) and any(w.cycles == 8 for w in longer)
