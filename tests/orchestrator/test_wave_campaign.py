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

import numpy as np
import pytest

from tests.testing.campaign import WAVE_SHAPES, rows, write_campaign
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
