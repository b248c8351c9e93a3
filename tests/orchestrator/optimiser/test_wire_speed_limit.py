"""The optimiser never proposes a setting the rig's guard refuses on speed.

The guard (``drivers.limits.SafetyLimits.check``) checks ``4*A*f`` on the float32 values the
wire carries; a setting on the speed limit in float64 can be over it once rounded. Every
test here decides acceptance by the real guard and by the bytes of the START_WAVE frame
the driver would send (decoded as the device decodes them), not by the optimiser's own test.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from drivers import protocol as p
from drivers.errors import SafetyLimitError
from drivers.limits import SafetyLimits
from drivers.waveform import Waveform
from orchestrator.optimiser import Proposer, SearchSpace, Setting
from orchestrator.optimiser.design import design_candidates, grid_design
from orchestrator.optimiser.space import Choice
from tests.testing.campaign import campaign_yaml


def _rig_accepts(
    s: Setting, max_speed_deg_s: float, max_amplitude_deg: float, max_f: float
) -> bool:
    """Whether the driver's guard lets the setting through (plan_for's conversion to SI)."""
    limits = SafetyLimits.from_degrees(
        max_amplitude_deg=max_amplitude_deg,
        max_frequency_hz=max_f,
        max_speed_deg_s=max_speed_deg_s,
        max_excursion_deg=90.0,
    )
    wave = Waveform(s.frequency_hz, math.radians(s.amplitude_deg), 0.0)
    try:
        limits.check(wave)
    except SafetyLimitError as exc:
        assert exc.limit.startswith("max_speed"), exc  # only the speed is under test here
        return False
    return True


def _wire_speed_rad_s(s: Setting) -> float:
    """4*A*f of the wave as the device decodes the START_WAVE payload (rad/s)."""
    payload = p.pack_wave_start(
        p.WaveStart(s.frequency_hz, math.radians(s.amplitude_deg), 0.0, 2, 10, 1)
    )
    ws = p.unpack_wave_start(payload)
    return 4.0 * ws.amplitude_rad * ws.frequency_hz


def test_the_reported_setting_on_the_limit_is_played_not_refused() -> None:
    # Issue 25: 4.5 Hz x 33.33 deg under 600 deg/s; the rig computed 600.00002 deg/s and
    # abandoned the trial. 600 / (4 * 4.5) = 33.333... deg is exactly on the limit.
    space = SearchSpace.from_config({"values": [1.0, 4.5]}, {"min": 5.0, "max": 40.0}, None, 600.0)
    on_limit = Setting(4.5, 600.0 / (4 * 4.5))
    assert not _rig_accepts(on_limit, 600.0, 40.0, 8.0)  # the trap: on the limit in float64
    with pytest.raises(SafetyLimitError, match=r"600\.0000\d+ deg/s is beyond the allowed 600 "):
        SafetyLimits.from_degrees(max_speed_deg_s=600.0).check(
            Waveform(4.5, math.radians(on_limit.amplitude_deg))
        )  # the refusal shows the two numbers apart, not "600 is beyond 600"
    assert not space.is_feasible(on_limit)  # so the optimiser does not count it as feasible
    # The proposer's repair of a candidate past the limit at 4.5 Hz lands where the rig
    # plays it, a float32 step under the limit, not somewhere far inside.
    proposer = Proposer(space, acquisition="random")
    repaired = proposer._finalise(np.array([4.5, 40.0]))
    assert repaired.frequency_hz == 4.5
    assert _rig_accepts(repaired, 600.0, 40.0, 8.0)
    assert _wire_speed_rad_s(repaired) <= math.radians(600.0)
    assert repaired.amplitude_deg == pytest.approx(100.0 / 3.0, rel=1e-6)


@st.composite
def spaces(draw: st.DrawFn) -> tuple[SearchSpace, float]:
    """A space the speed limit cuts, frequency a range or a set, with its limit."""
    f_lo = draw(st.floats(0.1, 3.0))
    f_hi = f_lo + draw(st.floats(0.1, 6.0))
    a_lo = draw(st.floats(0.5, 20.0))
    a_hi = a_lo + draw(st.floats(0.5, 40.0))
    v = 4 * f_lo * a_lo + draw(st.floats(0.01, 1.0)) * 4 * (f_hi * a_hi - f_lo * a_lo)
    if draw(st.booleans()):
        frequency: dict = {"min": f_lo, "max": f_hi}
    else:  # a set whose values reach past the limit, one of them exactly on it at a_hi
        frequency = {"values": sorted({f_lo, f_hi, v / (4 * a_hi)})}
    amplitude = {"min": a_lo, "max": a_hi}
    try:
        space = SearchSpace.from_config(frequency, amplitude, None, v)
    except ValueError:  # the slowest corner is past the limit once on the wire
        assume(False)
    return space, v


def _near_limit_and_corners(space: SearchSpace, v: float, t: float) -> list[np.ndarray]:
    """Candidates a search produces: the box's corners, points on the limit curve (from both
    axes) and a rounding error either side of it."""
    (f_lo, a_lo), (f_hi, a_hi) = space.bounds
    f = f_lo + t * (f_hi - f_lo)
    a = a_lo + t * (a_hi - a_lo)
    points = [(f_lo, a_lo), (f_lo, a_hi), (f_hi, a_lo), (f_hi, a_hi)]
    for fa in ((v / (4 * a), a), (f, v / (4 * f))):
        for ulps in (-3, -1, 0, 1, 3):
            points.append(tuple(x * (1 + ulps * 2.0**-52) for x in fa))
            points.append(tuple(x * (1 + ulps * 2.0**-24) for x in fa))
    return [np.array(pt, dtype=np.float64) for pt in points]


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(spaces(), st.floats(0.0, 1.0))
def test_whatever_the_proposer_repairs_or_designs_the_rig_accepts(case, t: float) -> None:
    space, v = case
    (f_lo, a_lo), (f_hi, a_hi) = space.bounds
    moves_amplitude = isinstance(space.frequency_hz, Choice)
    lim_a, lim_f = a_hi * 1.01, f_hi * 1.01  # the bounds are not under test, the speed is
    proposer = Proposer(space, acquisition="random")
    for x in _near_limit_and_corners(space, v, t):
        s = proposer._finalise(x)
        # The repair loses no candidate whose line (the fixed axis's value) reaches inside ...
        slowest = (
            Setting(s.frequency_hz, a_lo) if moves_amplitude else Setting(f_lo, s.amplitude_deg)
        )
        assert space.is_feasible(s) or not space.is_feasible(slowest), (x, s)
        if not space.is_feasible(s):
            continue  # the search drops it, as it drops any infeasible point
        # ... and the rig plays what it keeps, by its guard and by the wire's bytes.
        assert _rig_accepts(s, v, lim_a, lim_f), (x, s)
        assert _wire_speed_rad_s(s) <= math.radians(v), (x, s)
    design = [s for s, _ in zip(design_candidates(space, seed=0), range(8), strict=False)]
    for s in [*design, *grid_design(space), proposer.propose([]).setting]:
        assert _rig_accepts(s, v, lim_a, lim_f), s


RANGES = ({"min": 0.5, "max": 4.8}, {"min": 5, "max": 30})
GRID = [{"frequency": 4.8, "amplitude_deg": 5}, {"frequency": 0.5, "amplitude_deg": 30}]


@pytest.mark.parametrize(
    ("f_max", "frequency", "amplitude", "optimiser"),
    [
        (4.8, *RANGES, None),
        (3.7, {"values": [1.0, 3.7]}, {"values": [10, 30]}, None),
        (3.7, {"min": 1, "max": 3.7}, {"values": [30]}, None),
        (3.7, {"min": 1, "max": 3.7}, {"min": 5, "max": 20}, None),
        (4.8, *RANGES, {"acquisition": "grid", "grid": GRID}),
    ],
    ids=["ranges", "values", "mixed", "frequency", "grid"],
)
def test_a_space_reaching_the_rigs_amplitude_and_frequency_limits_is_played_there(
    f_max: float, frequency: dict[str, Any], amplitude: dict[str, Any], optimiser: dict | None
) -> None:
    # 30 deg and 4.8 or 3.7 Hz round up to float32 (30.000001 deg, 4.8000002 Hz): a
    # setting on such a limit was refused by the rig's guard, an abandoned trial each time.
    from orchestrator.campaign.plan import RunWaveform
    from orchestrator.campaign.setup import build_proposer, open_rig, plan_for
    from orchestrator.config import parse_campaign

    text = campaign_yaml(
        bare=True,
        name="at-the-limits",
        rig={
            "port": "sim://dragonskin?seed=1",
            "limits": {"max_amplitude_deg": 30, "max_frequency_hz": f_max, "max_speed_deg_s": 720},
        },
        search_space={"frequency": frequency, "amplitude_deg": amplitude},
        optimiser=optimiser,
    )
    config = parse_campaign(text, "limits.yaml")
    proposer = build_proposer(config)
    space = proposer.space
    (f_lo, a_lo), (f_hi, a_hi) = space.bounds
    assert f_hi == pytest.approx(f_max, rel=1e-7)
    corners = [proposer._finalise(np.array(c)) for c in ((f_hi, a_hi), (f_lo, a_hi), (f_hi, a_lo))]
    settings_ = [
        *corners,
        *grid_design(space),
        *(proposer.grid or ()),
        proposer.propose([]).setting,
    ]
    rig = open_rig(config)  # the guard a run plays through, limits from the same file
    try:
        for s in settings_:
            plan = plan_for(config, 0, s.frequency_hz, s.amplitude_deg)
            (run_step,) = [step for step in plan.acquire if isinstance(step, RunWaveform)]
            rig.limits.check(run_step.waveform)  # raises SafetyLimitError if refused
    finally:
        rig.close()
