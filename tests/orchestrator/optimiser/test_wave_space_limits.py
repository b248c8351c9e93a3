"""No proposal over the wave's space breaks the speed limit of its shape or a linear constraint.

Property test over random spaces: frequency and amplitude ranges, an offset range, a subset
of the shapes, a rise-fraction range with the asymmetric wave, a speed limit and up to two
random linear constraints written as text. Truth, for every proposal of the initial design
and of the model phase: the rig's own guard (``drivers.limits.SafetyLimits.check`` on the
wave it would play) and the closed form of the peak speed, ``k * A * f <= v`` with ``k`` 4
(triangle), 2 pi (sine) or 2 / min(r, 1 - r) (asymmetric), both computed here; each linear
constraint evaluated here from the coefficients the test drew (not from the parser's
result); every variable within its range.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, Phase, assume, given, settings
from hypothesis import strategies as st

from drivers.errors import SafetyLimitError
from drivers.limits import SafetyLimits
from drivers.waveform import Waveform
from orchestrator.optimiser.linear_constraints import parse_all
from orchestrator.optimiser.space import Range, SearchSpace, Setting
from orchestrator.optimiser.types import Observation
from orchestrator.optimiser.wave_proposer import WaveProposer
from orchestrator.optimiser.wave_space import VARIABLES, WaveSpace, feasible_candidates

# A failing space is printed as drawn: shrinking one costs minutes of proposals.
NO_SHRINK = [Phase.explicit, Phase.reuse, Phase.generate]

Drawn = tuple[WaveSpace, list[tuple[dict[str, float], float]], float]


@st.composite
def spaces(draw: st.DrawFn) -> Drawn:
    f_lo = draw(st.floats(0.2, 3.0))
    f_hi = f_lo + draw(st.floats(0.1, 4.0))
    a_lo = draw(st.floats(1.0, 20.0))
    a_hi = a_lo + draw(st.floats(0.5, 20.0))
    speed = draw(st.floats(4.2 * f_lo * a_lo, 4.0 * f_hi * a_hi + 10.0))
    off = sorted(draw(st.lists(st.floats(-15.0, 15.0), min_size=2, max_size=2)))
    shapes = draw(st.sets(st.sampled_from(["triangle", "sine", "asymmetric"]), min_size=1))
    shapes_t = tuple(s for s in ("triangle", "sine", "asymmetric") if s in shapes)
    rise = sorted(draw(st.lists(st.floats(0.1, 0.9), min_size=2, max_size=2)))
    if "asymmetric" not in shapes_t:
        rise = [0.5, 0.5]
    lo = {
        "frequency_hz": f_lo,
        "amplitude_deg": a_lo,
        "offset_deg": off[0],
        "rise_fraction": rise[0],
    }
    hi = {
        "frequency_hz": f_hi,
        "amplitude_deg": a_hi,
        "offset_deg": off[1],
        "rise_fraction": rise[1],
    }
    drawn: list[tuple[dict[str, float], float]] = []
    for _ in range(draw(st.integers(0, 2))):
        names = draw(st.lists(st.sampled_from(VARIABLES), min_size=1, max_size=2, unique=True))
        coef = {n: draw(st.sampled_from([-2.0, -1.0, -0.5, 0.5, 1.0, 3.0])) for n in names}
        at = {n: lo[n] + draw(st.floats(0.2, 0.9)) * (hi[n] - lo[n]) for n in names}
        drawn.append((coef, sum(c * at[n] for n, c in coef.items())))
    texts = [" + ".join(f"{c}*{n}" for n, c in coef.items()) + f" <= {b!r}" for coef, b in drawn]
    base = SearchSpace.from_config(
        {"min": f_lo, "max": f_hi}, {"min": a_lo, "max": a_hi}, max_speed_deg_s=speed
    )
    space = WaveSpace(
        base,
        Range(*off),
        shapes_t,
        Range(*rise),
        parse_all(texts, VARIABLES),
        max_excursion_deg=50.0,
    )
    return space, drawn, speed


def _check(
    s: Setting, space: WaveSpace, drawn: list[tuple[dict[str, float], float]], v: float
) -> None:
    assert s.shape in space.shapes
    r = 0.5 if s.rise_fraction is None else s.rise_fraction
    assert s.rise_fraction is None or s.shape == "asymmetric"
    k = {"triangle": 4.0, "sine": 2.0 * math.pi, "asymmetric": 2.0 / min(r, 1.0 - r)}[s.shape]
    assert k * s.amplitude_deg * s.frequency_hz <= v * (1 + 1e-9), (s, v)
    guard = SafetyLimits.from_degrees(
        max_amplitude_deg=90,
        max_frequency_hz=50,
        max_speed_deg_s=v,
        max_offset_deg=90,
        min_offset_deg=-90,
        max_excursion_deg=180,
    )
    wave = Waveform(
        s.frequency_hz,
        math.radians(s.amplitude_deg),
        math.radians(s.offset_deg or 0.0),
        shape=s.shape,
        rise_fraction=r,
    )
    try:
        guard.check(wave)
    except SafetyLimitError as exc:  # pragma: no cover - the failure's message
        raise AssertionError(f"the rig's guard refuses {s}: {exc}") from None
    values = {
        "frequency_hz": s.frequency_hz,
        "amplitude_deg": s.amplitude_deg,
        "offset_deg": s.offset_deg,
        "rise_fraction": r,
    }
    for coef, bound in drawn:
        lhs = sum(c * values[n] for n, c in coef.items())
        assert lhs <= bound + 1e-9 * max(1.0, abs(bound)), (s, coef, bound)
    assert abs(s.offset_deg or 0.0) + s.amplitude_deg <= 50.0 + 1e-9
    lo, hi = space.bounds
    tol = 1e-9 * np.maximum(1.0, np.abs(hi))
    x = np.array([s.frequency_hz, s.amplitude_deg, s.offset_deg, r])
    inside = (x >= lo - tol) & (x <= hi + tol)
    inside[3] |= s.shape != "asymmetric"  # the rise fraction is the asymmetric wave's only
    assert np.all(inside), (x, lo, hi)


def _history(space: WaveSpace, n: int, seed: int) -> list[Observation]:
    x, codes = feasible_candidates(space, seed, 64)
    rng = np.random.default_rng(seed)
    out = []
    for xi, ci in list(zip(x, codes, strict=True))[:n]:
        s = space.setting(xi, int(ci))
        out.append(
            Observation(
                s.frequency_hz,
                s.amplitude_deg,
                float(rng.normal()),
                offset_deg=s.offset_deg,
                shape=s.shape,
                rise_fraction=s.rise_fraction,
            )
        )
    return out


@settings(
    max_examples=25,
    deadline=None,
    suppress_health_check=[HealthCheck.filter_too_much],
    phases=NO_SHRINK,
)
@given(spaces(), st.integers(0, 2**16))
def test_the_initial_design_keeps_every_limit(drawn: Drawn, seed: int) -> None:
    space, constraints, v = drawn
    assume(len(feasible_candidates(space, 0, 4096)[0]) > 0)
    proposer = WaveProposer(space, initial_design=6, seed=seed)
    history: list[Observation] = []
    for _ in range(4):
        p = proposer.propose(history)
        assert p.phase == "initial"
        _check(p.setting, space, constraints, v)
        s = p.setting
        history.append(
            Observation(
                s.frequency_hz,
                s.amplitude_deg,
                0.0,
                offset_deg=s.offset_deg,
                shape=s.shape,
                rise_fraction=s.rise_fraction,
            )
        )


@settings(
    max_examples=6,
    deadline=None,
    suppress_health_check=[HealthCheck.filter_too_much],
    phases=NO_SHRINK,
)
@given(spaces(), st.integers(0, 2**16))
def test_the_model_phase_keeps_every_limit(drawn: Drawn, seed: int) -> None:
    space, constraints, v = drawn
    history = _history(space, 4, seed)
    assume(len(history) == 4)
    p = WaveProposer(space, initial_design=4, seed=seed, raw_samples=128, num_restarts=2).propose(
        history
    )
    assert p.phase == "model"
    _check(p.setting, space, constraints, v)
