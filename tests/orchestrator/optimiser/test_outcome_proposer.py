"""The outcome proposer on closed-form outcomes: pending settings are not proposed again,
a proposal repeats exactly from the same inputs, and a constraint keeps the proposal where
the closed form says it is feasible; and a proposal never waits on BoTorch's C++ kernel build.

Independent truths: the outcomes are written here as closed forms of the setting (two
objectives that conflict along the frequency; an objective growing with both axes under a
bound on their sum), so what is feasible or distinct is read off the formulas.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from orchestrator.optimiser import Observation, SearchSpace, Setting
from orchestrator.optimiser.design import same_setting
from orchestrator.optimiser.outcome_proposer import OutcomeProposer, OutcomeSpec

SPACE = SearchSpace.from_config({"min": 1.0, "max": 4.0}, {"min": 10, "max": 30})


def _u(s: Setting) -> tuple[float, float]:
    return (s.frequency_hz - 1.0) / 3.0, (s.amplitude_deg - 10.0) / 20.0


def _two(s: Setting) -> tuple[float, float]:
    u0, _ = _u(s)
    return -((u0 - 0.2) ** 2), -((u0 - 0.8) ** 2)  # best at 0.2 and 0.8: a front between


def _history(fn, n: int, prop: OutcomeProposer) -> list[Observation]:  # type: ignore[no-untyped-def]
    history: list[Observation] = []
    for _ in range(n):
        s = prop.propose(history).setting
        y = fn(s)
        history.append(Observation(s.frequency_hz, s.amplitude_deg, y[0], outcomes=tuple(y)))
    return history


def test_pending_settings_are_not_proposed_again_and_a_proposal_repeats() -> None:
    prop = OutcomeProposer(SPACE, OutcomeSpec((True, True)), "qlognehvi", initial_design=4, seed=3)
    history = _history(_two, 7, prop)
    first = prop.propose(history)
    assert first.phase == "model"
    again = OutcomeProposer(SPACE, OutcomeSpec((True, True)), "qlognehvi", initial_design=4, seed=3)
    assert again.propose(history).decision() == first.decision()
    pending = [first.setting]
    second = prop.propose(history, pending=pending)
    pending.append(second.setting)
    third = prop.propose(history, pending=pending)
    for a, b in ((first, second), (first, third), (second, third)):
        assert not same_setting(SPACE, a.setting, b.setting)


def test_a_constrained_proposal_lies_where_the_closed_form_is_feasible() -> None:
    def grows(s: Setting) -> tuple[float, float]:
        u0, u1 = _u(s)
        return u0 + u1, u0 + u1  # the objective, and the constrained outcome (<= 1)

    spec = OutcomeSpec((True,), bounds=((float("-inf"), 1.0),))
    prop = OutcomeProposer(SPACE, spec, "qlognei", initial_design=5, seed=1)
    history = _history(grows, 10, prop)
    proposed = prop.propose(history)
    assert proposed.phase == "model"
    total = sum(_u(proposed.setting))
    assert 0.8 <= total <= 1.05, total  # at the bound, not past it (unconstrained: 2)


def test_a_stale_torch_extension_lock_does_not_stall_a_two_objective_proposal(
    tmp_path: Path,
) -> None:
    # A process killed while BoTorch JIT-compiled its fused qLogNEHVI kernel leaves torch's
    # build lock behind; torch then waits on it forever. With that lock in place, a model
    # proposal must still come back (it uses BoTorch's pure-PyTorch path).
    (tmp_path / "logei_fused_ext").mkdir()
    (tmp_path / "logei_fused_ext" / "lock").touch()
    script = (  # two objectives that conflict along the frequency, as _two above
        "from orchestrator.optimiser import Observation, SearchSpace\n"
        "from orchestrator.optimiser.outcome_proposer import OutcomeProposer, OutcomeSpec\n"
        "space = SearchSpace.from_config({'min': 1.0, 'max': 4.0}, {'min': 10, 'max': 30})\n"
        "prop = OutcomeProposer(space, OutcomeSpec((True, True)), 'qlognehvi', initial_design=4)\n"
        "history = []\n"
        "for _ in range(6):\n"
        "    s = prop.propose(history)\n"
        "    u = (s.setting.frequency_hz - 1.0) / 3.0\n"
        "    y = (-((u - 0.2) ** 2), -((u - 0.8) ** 2))\n"
        "    f, a = s.setting.frequency_hz, s.setting.amplitude_deg\n"
        "    history.append(Observation(f, a, y[0], outcomes=y))\n"
        "print(s.phase)\n"
    )
    repo = Path(__file__).resolve().parents[3]
    env = {**os.environ, "TORCH_EXTENSIONS_DIR": str(tmp_path), "PYTHONPATH": str(repo)}
    done = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["model"]
