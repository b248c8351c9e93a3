"""Property test: whatever the space and the history, a proposal respects the rig's limits."""

from __future__ import annotations

import math
import os

import pytest
from hypothesis import HealthCheck, given, reject, settings
from hypothesis import strategies as st

from orchestrator.optimiser import (
    ABANDON_RADIUS,
    Observation,
    Proposer,
    SearchExhausted,
    SearchSpace,
)


@st.composite
def spaces_and_histories(draw: st.DrawFn) -> tuple[SearchSpace, list[Observation], str]:
    f_lo = draw(st.floats(0.2, 2.0))
    f_hi = f_lo + draw(st.floats(0.5, 5.0))
    freq: dict = {"min": f_lo, "max": f_hi}
    if draw(st.integers(0, 3)) == 0:  # sometimes a set of frequencies, ends included
        inner = draw(st.lists(st.floats(f_lo, f_hi), max_size=3))
        freq = {"values": [f_lo, f_hi, *inner]}
    if draw(st.booleans()):
        amp: dict = {
            "values": draw(
                st.lists(st.sampled_from([5, 10, 15, 20, 25, 30]), min_size=1, max_size=4)
            )
        }
    else:
        a_lo = draw(st.floats(2.0, 15.0))
        amp = {"min": a_lo, "max": a_lo + draw(st.floats(1.0, 25.0))}
    a_min = min(amp["values"]) if "values" in amp else amp["min"]
    a_max = max(amp["values"]) if "values" in amp else amp["max"]
    # A speed limit that cuts through the box (between its lowest and highest corner speeds).
    v_lo, v_hi = 4 * f_lo * a_min, 4 * f_hi * a_max
    v = v_lo + draw(st.floats(0.05, 1.0)) * (v_hi - v_lo)
    abandoned = []
    if draw(st.booleans()):  # a box of the space the rig must never visit
        f0 = draw(st.floats(f_lo, f_hi))
        a0 = draw(st.floats(a_min, a_max))
        abandoned.append(
            {"frequency_hz": [f0, f0 + 0.3 * (f_hi - f_lo)], "amplitude_deg": [a0, a0 + 5]}
        )
    try:
        space = SearchSpace.from_config(
            frequency=freq,
            amplitude=amp,
            max_speed_deg_s=v,
            abandoned=abandoned,
        )
    except ValueError as exc:  # the region covered every feasible setting: not a valid case
        assert "no feasible setting" in str(exc)
        reject()
    n = draw(st.integers(2, 9))
    hist = []
    for i in range(n):
        f = draw(st.floats(f_lo, f_hi))
        a = draw(st.floats(a_min, a_max))
        others = ["completed"] * 3 + ["failed", "abandoned", "interrupted"]
        status = "completed" if i < 2 else draw(st.sampled_from(others))
        value = draw(st.floats(-1.0, 1.0)) if status == "completed" else None
        hist.append(Observation(f, a, value, status=status))
    acquisition = draw(st.sampled_from(["ei_plus", "ucb", "log_ei", "random"]))
    return space, hist, acquisition


@pytest.mark.slow
@settings(
    max_examples=int(os.environ.get("OPTIMISER_EXAMPLES", "25")),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(spaces_and_histories())
def test_proposals_respect_speed_bounds_sets_and_abandoned(case) -> None:
    space, hist, acquisition = case
    prop = Proposer(space, acquisition=acquisition, initial_design=2, seed=3, raw_samples=128)
    (f_lo, a_lo), (f_hi, a_hi) = space.bounds

    def abandoned_near(f: float, a: float) -> bool:
        return any(
            o.status == "abandoned"
            and math.hypot(
                (f - o.frequency_hz) / (f_hi - f_lo),
                (a - o.amplitude_deg) / (a_hi - a_lo) if a_hi > a_lo else 0.0,
            )
            <= ABANDON_RADIUS
            for o in hist
        )

    try:
        proposal = prop.propose(hist)
    except SearchExhausted:
        # Only right when nothing is left: a finite space whose every feasible setting
        # (speed limit, abandoned regions) was abandoned. Enumerated independently here.
        assert hasattr(space.frequency_hz, "values") and hasattr(space.amplitude_deg, "values")
        left = [
            (f, a)
            for f in space.frequency_hz.values
            for a in space.amplitude_deg.values
            if 4.0 * a * f <= space.max_speed_deg_s
            and not any(
                r.frequency_hz[0] <= f <= r.frequency_hz[1]
                and r.amplitude_deg[0] <= a <= r.amplitude_deg[1]
                for r in space.abandoned_regions
            )
            and not abandoned_near(f, a)
        ]
        assert left == []
        return
    f, a = proposal.setting.frequency_hz, proposal.setting.amplitude_deg
    # The servo's angular speed of the triangle wave. The rig's guard (which the proposal is
    # held to, on the wire's float32 values: test_wire_speed_limit.py) computes it in rad/s;
    # in deg/s the same setting can read one rounding step over, hence the 1e-12.
    assert 4.0 * a * f <= space.max_speed_deg_s * (1 + 1e-12)
    assert f_lo <= f <= f_hi
    assert a_lo <= a <= a_hi
    if hasattr(space.amplitude_deg, "values"):
        assert a in space.amplitude_deg.values
    if hasattr(space.frequency_hz, "values"):
        assert f in space.frequency_hz.values
    for r in space.abandoned_regions:
        inside_f = r.frequency_hz[0] <= f <= r.frequency_hz[1]
        assert not (inside_f and r.amplitude_deg[0] <= a <= r.amplitude_deg[1])
    assert not abandoned_near(f, a)
