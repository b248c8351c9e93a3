"""A campaign over the wave's shape on the twin finds the shape, and the frequency, a dense
sweep of the twin says is best.

The campaign (``WAVE_SHAPES``) maximises thrust over the triangle and the sine and f/f0
0.3..1.2 at 20 deg under a 300 deg/s speed limit, which binds each shape at its own
frequency (4*A*f: 3.75 Hz; 2*pi*A*f: 2.39 Hz). Independent truth: the twin's noiseless
thrust (``wave_truth``: the twin played each wave from rest) on a sweep of 16 frequencies per
shape up to that shape's limit. Stated: after 10 trials the best trial is of the sweep's best
shape and its true thrust is at least 90 % of the sweep's best; every trial was played as
proposed (the stored wave's shape and offset are the proposal's) and within its shape's
speed limit.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.testing.campaign import WAVE_SHAPES, rows, run_workers, write_campaign
from tests.testing.cli import run_tentacle
from tests.testing.fronts import wave_truth

F0_HZ = 3.2
SPEED_DEG_S = 300.0
FACTOR = {"triangle": 4.0, "sine": 2.0 * math.pi}


@pytest.mark.slow
def test_a_campaign_over_the_shape_finds_the_sweeps_best_shape(tmp_path: Path) -> None:
    path = write_campaign(tmp_path, trials=10, cycles=3, name="wave", **WAVE_SHAPES)
    done = run_tentacle("run", str(path), cwd=tmp_path, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    trials = [r for r in rows(tmp_path / "r.db") if r["status"] == "completed"]
    assert len(trials) == 10
    for r in trials:
        setting = json.loads(str(r["proposal_json"]))["setting"]
        wave = json.loads(str(r["recording_json"]))["waveform"]
        assert wave["shape"] == setting["shape"]
        assert math.isclose(math.degrees(wave["offset_rad"]), setting["offset_deg"], abs_tol=1e-9)
        speed = FACTOR[setting["shape"]] * float(r["amplitude_deg"]) * float(r["frequency_hz"])
        assert speed <= SPEED_DEG_S * (1 + 1e-9)
    best = max(trials, key=lambda r: float(r["objective"]))
    best_shape = json.loads(str(best["proposal_json"]))["setting"]["shape"]
    # Each trial's document says the wave the optimiser proposed and the rig played.
    shown = run_tentacle("results", "show", "wave", "--db", str(tmp_path / "r.db"), "--json")
    docs = {t["index"]: t for t in json.loads(shown.stdout)["trials"]}
    for r in trials:
        setting = json.loads(str(r["proposal_json"]))["setting"]
        assert docs[r["idx"]]["wave_shape"] == setting["shape"]
        assert docs[r["idx"]]["rise_fraction"] is None  # neither shape has one
    if len({docs[r["idx"]]["wave_shape"] for r in trials}) > 1:
        table = run_tentacle("results", "show", "wave", "--db", str(tmp_path / "r.db")).stdout
        assert "wave" in table and "sine" in table and "triangle" in table

    sweep: dict[str, float] = {}
    for shape, k in FACTOR.items():
        top = min(1.2 * F0_HZ, SPEED_DEG_S / (k * 20.0))
        waves = [(f, 20.0, shape, 0.5) for f in np.linspace(0.3 * F0_HZ, top, 16)]
        sweep[shape] = float(wave_truth("dragonskin", waves, "thrust_mean_n").max())
    assert best_shape == max(sweep, key=lambda s: sweep[s]), (best_shape, sweep)
    (truth,) = wave_truth(
        "dragonskin", [(float(best["frequency_hz"]), 20.0, best_shape, 0.5)], "thrust_mean_n"
    )
    assert truth >= 0.9 * sweep[best_shape], (truth, sweep)


@pytest.mark.slow
def test_a_wave_campaign_resumed_repeats_the_uninterrupted_one(tmp_path: Path) -> None:
    """Truth: the same campaign run to 6 trials in one go, against 3 trials then
    ``run --resume --extend`` to 6: every trial's wave, objective and proposal (less its
    timings) are the same."""
    whole = write_campaign(
        tmp_path, trials=6, cycles=3, name="wave", db="a.db", file="a.yaml", **WAVE_SHAPES
    )
    assert run_tentacle("run", str(whole), cwd=tmp_path, timeout=900).returncode == 0
    first = write_campaign(
        tmp_path, trials=3, cycles=3, name="wave", db="b.db", file="b.yaml", **WAVE_SHAPES
    )
    assert run_tentacle("run", str(first), cwd=tmp_path, timeout=900).returncode == 0
    later = write_campaign(
        tmp_path, trials=6, cycles=3, name="wave", db="b.db", file="b.yaml", **WAVE_SHAPES
    )
    again = run_tentacle("run", str(later), "--resume", "--extend", cwd=tmp_path, timeout=900)
    assert again.returncode == 0, again.stderr[-3000:]

    def trials(db: str) -> list[tuple[object, ...]]:
        out = []
        for r in rows(tmp_path / db):
            proposal = json.loads(str(r["proposal_json"]))
            proposal.pop("fit_seconds")
            proposal.pop("generation_seconds")
            out.append(
                (
                    r["idx"],
                    r["frequency_hz"],
                    r["amplitude_deg"],
                    r["offset_deg"],
                    r["objective"],
                    proposal,
                )
            )
        return out

    assert len(trials("a.db")) == 6
    assert trials("b.db") == trials("a.db")


def _observation(r: dict[str, Any]) -> Any:
    """The optimiser's view of a stored trial, built here from its raw row: the wave is the
    one its proposal chose."""
    from orchestrator.optimiser import Observation

    wave = {
        k: v
        for k, v in json.loads(str(r["proposal_json"]))["setting"].items()
        if k in ("offset_deg", "shape", "rise_fraction")
    }
    value = float(r["objective"]) if r["status"] == "completed" else None
    return Observation(
        float(r["frequency_hz"]), float(r["amplitude_deg"]), value, r["status"], **wave
    )


@pytest.mark.slow
def test_three_workers_share_a_wave_campaign(tmp_path: Path) -> None:
    """Three ``tentacle run --worker`` processes on one wave campaign, on real-time simulated
    rigs (a trial outlasts a proposal, so proposals are made while other waves run). Truth:
    each shape's speed limit in closed form, every wave played as proposed and none while
    the same wave ran elsewhere, and the proposer run again here on what each model
    proposal says it saw (the observations, built from the raw rows, and the waves then
    running): a pure function, it must give the same wave."""
    from orchestrator.campaign.setup import build_proposer
    from orchestrator.config import load_campaign
    from orchestrator.optimiser import Setting

    budget = 9
    path = write_campaign(
        tmp_path,
        trials=budget,
        cycles=3,
        name="wave",
        query="&realtime=1",
        **{**WAVE_SHAPES, "budget": {"max_trials": budget, "max_concurrent": 3}},
    )
    run_workers(path, tmp_path)
    every = rows(tmp_path / "r.db")
    trials = [r for r in every if r["status"] == "completed"]
    assert len(trials) == budget
    for r in trials:
        details = json.loads(str(r["proposal_json"]))
        setting = details["setting"]
        assert json.loads(str(r["recording_json"]))["waveform"]["shape"] == setting["shape"]
        speed = FACTOR[setting["shape"]] * float(r["amplitude_deg"]) * float(r["frequency_hz"])
        assert speed <= SPEED_DEG_S * (1 + 1e-9)
        running = {(p["frequency_hz"], p.get("shape")) for p in details["computed_from"]["pending"]}
        assert (float(r["frequency_hz"]), setting["shape"]) not in running
    proposer = build_proposer(load_campaign(path))
    by_id = {r["id"]: r for r in every}
    saw_running = 0
    for r in trials:
        details = json.loads(str(r["proposal_json"]))
        if details["phase"] != "model":
            continue
        seen = details["computed_from"]
        pending = [
            Setting(p["frequency_hz"], p["amplitude_deg"], p.get("offset_deg"), p.get("shape"))
            for p in seen["pending"]
        ]
        saw_running += any(p.get("shape") for p in seen["pending"])
        history = [_observation(by_id[i]) for i in seen["observed_trial_ids"]]
        again = proposer.propose(history, seen["warm_start"], pending, rig=seen["rig"])
        assert (again.setting.frequency_hz, again.setting.shape) == (
            pytest.approx(float(r["frequency_hz"]), rel=1e-12),
            details["setting"]["shape"],
        )
    assert saw_running >= 1  # a model proposal was made while other waves ran
