"""Behaviour of the Bayesian optimiser: phases, the over-exploitation rule, failed and abandoned
trials, grids, and exact reproducibility across processes."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import numpy as np
import pytest

from orchestrator.optimiser import (
    ABANDON_RADIUS,
    Observation,
    Proposal,
    Proposer,
    SearchExhausted,
    SearchSpace,
    Setting,
)

ROOT = Path(__file__).resolve().parents[3]

# A smooth bump with a known maximum of 1.0 at (2.0 Hz, 20 deg) on 1..5 Hz x 5..30 deg.
F_OPT, A_OPT = 2.0, 20.0


def bump(f: float, a: float) -> float:
    return math.exp(-(((f - F_OPT) / 1.2) ** 2) - ((a - A_OPT) / 15.0) ** 2)


def box_space(**kw: object) -> SearchSpace:
    return SearchSpace.from_config(
        frequency={"min": 1.0, "max": 5.0}, amplitude={"min": 5, "max": 30}, **kw
    )


def unit_distance(a: Setting, b: Setting, lo=(1.0, 5.0), hi=(5.0, 30.0)) -> float:
    return math.hypot(
        (a.frequency_hz - b.frequency_hz) / (hi[0] - lo[0]),
        (a.amplitude_deg - b.amplitude_deg) / (hi[1] - lo[1]),
    )


def spread_history() -> list[Observation]:
    pts = [(1.3, 8.0), (4.6, 27.0), (3.2, 12.0), (1.8, 25.0), (4.0, 6.0)]
    return [Observation(f, a, bump(f, a)) for f, a in pts]


# ------------------------------------------------------------------------- search space


def test_ratio_frequencies_are_converted_with_f0() -> None:
    space = SearchSpace.from_config(
        frequency={"min": 0.1, "max": 1.5, "unit": "ratio"},
        amplitude={"values": [30, 10, 20]},
        f0_hz=3.2,
    )
    assert space.bounds[0, 0] == pytest.approx(0.32)
    assert space.bounds[1, 0] == pytest.approx(4.8)
    assert space.amplitude_deg.values == (10.0, 20.0, 30.0)


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"frequency": {"min": 0.1, "max": 1.5, "unit": "ratio"}}, "f0_hz"),
        ({"frequency": {"min": 3.0, "max": 1.0}}, "frequency.max"),
        ({"frequency": {"min": 1.0}}, "min and max"),
        ({"frequency": {"values": []}}, "frequency.values"),
        ({"frequency": {"min": 1.0, "max": float("nan")}}, "frequency.max"),
        ({"max_speed_deg_s": 10.0}, "no feasible setting"),
    ],
)
def test_bad_space_config_names_the_field(kwargs: dict, fragment: str) -> None:
    args = {"frequency": {"min": 1.0, "max": 5.0}, "amplitude": {"min": 5, "max": 30}} | kwargs
    with pytest.raises(ValueError, match=fragment):
        SearchSpace.from_config(**args)


def test_completed_observation_needs_a_finite_value() -> None:
    with pytest.raises(ValueError, match=r"Observation\.value"):
        Observation(2.0, 10.0, float("nan"))
    with pytest.raises(ValueError, match=r"Observation\.status"):
        Observation(2.0, 10.0, 1.0, status="done")  # type: ignore[arg-type]


# ------------------------------------------------------------------------- initial design


def test_initial_design_is_a_seeded_stratified_sobol_net() -> None:
    def design(seed: int) -> list[Setting]:
        prop, hist = Proposer(box_space(), seed=seed), []
        out = []
        for _ in range(4):
            p = prop.propose(hist)
            assert p.phase == "initial"
            out.append(p.setting)
            hist.append(Observation(p.setting.frequency_hz, p.setting.amplitude_deg, 0.0))
        return out

    first = design(7)
    assert first == design(7)
    assert first != design(8)
    # The first 4 points of a scrambled Sobol sequence form a (0,2,2)-net in base 2: exactly
    # one point in each quadrant of the box (the space maps linearly without a speed limit).
    quadrants = {(s.frequency_hz > 3.0, s.amplitude_deg > 17.5) for s in first}
    assert len(quadrants) == 4


# ------------------------------------------------------------------------- EI-plus


NOISE = 0.03


def clustered_history(rng: np.random.Generator) -> list[Observation]:
    """A 4 x 4 grid plus 20 noisy trials clustered at the optimum: EI wants to stay there."""
    hist = [
        Observation(f, a, bump(f, a) + rng.normal(0, NOISE))
        for f in np.linspace(1, 5, 4)
        for a in np.linspace(5, 30, 4)
    ]
    for _ in range(20):
        f = F_OPT + rng.normal(0, 0.05)
        a = A_OPT + rng.normal(0, 0.3)
        hist.append(Observation(f, a, bump(f, a) + rng.normal(0, NOISE)))
    return hist


def test_overexploitation_rule_fires_and_moves_the_point_away() -> None:
    hist = clustered_history(np.random.default_rng(5))
    plain = Proposer(box_space(), acquisition="log_ei", seed=0).propose(hist)
    plus = Proposer(box_space(), acquisition="ei_plus", seed=0).propose(hist)
    centre = Setting(F_OPT, A_OPT)
    # Plain EI sits in the cluster, where the posterior std is below 0.8 x the true noise std
    assert unit_distance(plain.setting, centre) < 0.07
    assert plain.posterior_std < 0.8 * NOISE
    # ... the plus rule notices and goes away from it, to where the model is uncertain.
    assert plus.overexploit_retries >= 1
    assert unit_distance(plus.setting, centre) > 0.15
    assert plus.posterior_std > 0.8 * NOISE


def test_overexploitation_rule_is_quiet_when_uncertainty_is_high() -> None:
    p = Proposer(box_space(), acquisition="ei_plus", seed=0).propose(spread_history())
    assert p.phase == "model"
    assert p.overexploit_retries == 0


def test_exploration_ratio_zero_disables_the_rule() -> None:
    hist = clustered_history(np.random.default_rng(5))
    p = Proposer(box_space(), acquisition="ei_plus", exploration_ratio=0.0, seed=0).propose(hist)
    assert p.overexploit_retries == 0
    assert unit_distance(p.setting, Setting(F_OPT, A_OPT)) < 0.07


# ------------------------------------------------------------------------- failed, abandoned


def test_failed_and_interrupted_trials_do_not_change_the_proposal() -> None:
    hist = spread_history()
    noisy = [
        *hist[:2],
        Observation(2.0, 20.0, 1e6, status="failed"),
        *hist[2:],
        Observation(4.9, 29.0, None, status="interrupted"),
        Observation(1.1, 6.0, -1e6, status="failed"),
    ]
    prop = Proposer(box_space(), seed=0)
    assert prop.propose(noisy).decision() == prop.propose(hist).decision()


@pytest.mark.parametrize("acquisition", ["ei_plus", "random", "ucb"])
def test_abandoned_settings_are_never_proposed_again(acquisition: str) -> None:
    prop = Proposer(box_space(), acquisition=acquisition, seed=0)
    hist = spread_history()
    for _ in range(3):
        first = prop.propose(hist).setting
        hist.append(Observation(first.frequency_hz, first.amplitude_deg, status="abandoned"))
        nxt = prop.propose(hist).setting
        for o in hist:
            if o.status == "abandoned":
                assert unit_distance(nxt, o.setting) > ABANDON_RADIUS


def test_abandoned_design_point_is_skipped() -> None:
    prop = Proposer(box_space(), seed=0)
    first = prop.propose([]).setting
    second = prop.propose(
        [Observation(first.frequency_hz, first.amplitude_deg, status="abandoned")]
    )
    assert second.phase == "initial"
    assert unit_distance(second.setting, first) > ABANDON_RADIUS


# ------------------------------------------------------------------------- grid


def test_grid_proposes_its_list_in_order_then_is_exhausted() -> None:
    space = SearchSpace.from_config(frequency={"min": 1.0, "max": 7.0}, amplitude={"values": [20]})
    plan = [Setting(float(f), 20.0) for f in range(1, 8)]
    prop = Proposer(space, acquisition="grid", grid=plan)
    hist: list[Observation] = []
    seen = []
    for i, s in enumerate(plan):
        p = prop.propose(hist)
        assert p.phase == "grid"
        seen.append(p.setting)
        if i == 2:  # a failed trial is retried at the same setting
            hist.append(Observation(s.frequency_hz, s.amplitude_deg, status="failed"))
            assert prop.propose(hist).setting == s
        hist.append(Observation(s.frequency_hz, s.amplitude_deg, 0.1 * i))
    assert seen == plan
    with pytest.raises(SearchExhausted, match="grid exhausted"):
        prop.propose(hist)


def test_grid_refuses_settings_beyond_the_servo_speed() -> None:
    space = SearchSpace.from_config(
        frequency={"min": 1.0, "max": 7.0}, amplitude={"values": [20]}, max_speed_deg_s=480
    )
    with pytest.raises(ValueError, match=r"grid\[6\]"):
        Proposer(space, acquisition="grid", grid=[Setting(float(f), 20.0) for f in range(1, 8)])


# ------------------------------------------------------------------------- finds the optimum


@pytest.mark.slow
def test_ei_plus_finds_a_known_maximum_within_fifteen_trials() -> None:
    prop = Proposer(box_space(max_speed_deg_s=600.0), seed=1)
    hist: list[Observation] = []
    warm = None
    for _ in range(15):
        p = prop.propose(hist, warm)
        warm = p.hyperparameters or warm
        s = p.setting
        hist.append(
            Observation(s.frequency_hz, s.amplitude_deg, bump(s.frequency_hz, s.amplitude_deg))
        )
    # The true maximum 1.0 is at (2 Hz, 20 deg), inside the speed limit (160 deg/s <= 600).
    assert max(o.value for o in hist) > 0.98


# ------------------------------------------------------------------------- reproducibility

_SCRIPT = textwrap.dedent(
    """
    import json, sys, torch
    torch.set_num_threads(int(sys.argv[1]))
    torch.manual_seed(int(sys.argv[2]))  # the caller's RNG state must not matter
    sys.path.insert(0, "tests/orchestrator/optimiser")
    from test_optimiser import decisions
    print(json.dumps(decisions(json.loads(sys.argv[3]))))
    """
)


def decisions(rows: list[list[float]]) -> list[dict]:
    """Proposals (cold, then warm-started from the first) for two acquisitions."""
    space = SearchSpace.from_config(
        frequency={"min": 0.1, "max": 1.5, "unit": "ratio"},
        amplitude={"values": [10, 20, 30]},
        f0_hz=3.2,
        max_speed_deg_s=400.0,
    )
    hist = [Observation(*row) for row in rows]
    out = []
    for name in ("ei_plus", "ucb"):
        prop = Proposer(space, acquisition=name, seed=11)
        first = prop.propose(hist)
        second = prop.propose(hist, warm_start=first.hyperparameters)
        out += [first.decision(), second.decision()]
    return out


@pytest.mark.slow
def test_proposals_are_identical_across_processes_and_thread_counts() -> None:
    rng = np.random.default_rng(5)
    rows = [
        [float(f), float(a), float(bump(f, a) + rng.normal(0, 0.02))]
        for f, a in zip(rng.uniform(0.4, 3.0, 9), rng.choice([10.0, 20.0, 30.0], 9), strict=True)
    ]
    outs = [json.dumps(decisions(rows))]
    for threads, torch_seed in ((1, 0), (2, 12345)):
        res = subprocess.run(
            [sys.executable, "-c", _SCRIPT, str(threads), str(torch_seed), json.dumps(rows)],
            cwd=ROOT,
            capture_output=True,
            text=True,
            check=True,
            timeout=120,
        )
        outs.append(res.stdout.strip().splitlines()[-1])
    # JSON floats print their shortest round-trip repr: equal text is equal bits.
    assert outs[0] == outs[1] == outs[2]
    for d in json.loads(outs[0]):
        s = d["setting"]
        assert d["phase"] == "model"
        assert s["amplitude_deg"] in (10.0, 20.0, 30.0)
        assert 4 * s["amplitude_deg"] * s["frequency_hz"] <= 400.0


def test_stored_proposal_survives_json_and_rebuilds() -> None:
    p = Proposer(box_space(), seed=0).propose(spread_history())
    stored = json.loads(json.dumps(p.to_dict()))
    back = Proposal.from_dict(stored)
    assert back.setting == p.setting
    assert back.decision() == p.decision()
    with pytest.raises(ValueError, match="frequency_hz and amplitude_deg"):
        Proposal.from_dict({"phase": "model", "acquisition": "ei_plus"})


def test_model_phase_raises_no_input_data_warning() -> None:
    from botorch.exceptions.warnings import InputDataWarning

    with warnings.catch_warnings():
        warnings.simplefilter("error", InputDataWarning)
        p = Proposer(box_space(), seed=0).propose(spread_history())
    assert p.phase == "model"


def test_ei_per_second_prefers_the_quicker_of_two_equal_peaks() -> None:
    # Two equal bumps, at 1.5 Hz and 4.5 Hz, seen symmetrically; a fixed cycle count makes a
    # trial at 4.5 Hz three times shorter than one at 1.5 Hz.
    space = SearchSpace.from_config(frequency={"min": 1.0, "max": 5.0}, amplitude={"values": [20]})

    def g(f: float) -> float:
        return math.exp(-(((f - 1.5) / 0.5) ** 2)) + math.exp(-(((f - 4.5) / 0.5) ** 2))

    hist = [Observation(f, 20.0, g(f), duration_s=12.0 / f) for f in (1.0, 2.0, 3.0, 4.0, 5.0)]
    for seed in range(3):  # plain EI picks either peak, depending on the seed
        p = Proposer(space, acquisition="ei_per_second_plus", seed=seed).propose(hist)
        assert p.phase == "model"
        assert 3.5 < p.setting.frequency_hz < 5.0
        assert "duration" in p.hyperparameters


def test_space_and_designs_import_without_torch() -> None:
    code = (
        "import sys; from orchestrator.optimiser import SearchSpace, grid_design; "
        "s = SearchSpace.from_config(frequency={'min': 1, 'max': 7}, amplitude={'values': [20]}); "
        "assert len(grid_design(s)) == 7; print('torch' in sys.modules)"
    )
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "False"


def test_flat_objective_gives_a_finite_proposal_at_the_constant() -> None:
    # A constant objective: the posterior mean everywhere is that constant (no NaN from a
    # zero outcome std), and the proposal is still a valid setting.
    hist = [Observation(o.frequency_hz, o.amplitude_deg, 0.37) for o in spread_history()]
    p = Proposer(box_space(max_speed_deg_s=300.0), seed=0).propose(hist)
    assert p.phase == "model"
    assert p.posterior_mean == pytest.approx(0.37, abs=1e-6)
    assert math.isfinite(p.posterior_std)
    assert 4 * p.setting.amplitude_deg * p.setting.frequency_hz <= 300.0
