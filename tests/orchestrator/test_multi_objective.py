"""Two objectives on the twin: the campaign's Pareto set against the twin's true front.

Independent truth: the twin's noiseless TWI and thrust (``Twin.true_metrics``) on a dense
sweep of the campaign's space (25 frequencies at each of its two amplitudes), its
non-dominated points found here by pairwise comparison; the campaign's Pareto set (``tentacle
results pareto --json``) re-evaluated on the same noiseless twin at its settings. Both
objectives are normalised by the true front's ranges. Stated distances: every point of the
found set within 0.08 of the true front (its generational distance, the mean, within 0.04),
and the found set's true hypervolume at least 85 % of the true front's (reference point: the
front's nadir less 10 % of its range), after 30 trials on one rig and on three workers.
And resume stays exact: a two-objective campaign killed with SIGKILL after its first model
proposals and resumed repeats, trial for trial, the one that never stopped.
"""

from __future__ import annotations

import itertools
import json
import signal
from pathlib import Path

import numpy as np
import pytest

from tests.testing.campaign import (
    COMPARED,
    TWO_OBJECTIVES,
    decision,
    final_attempts,
    rows,
    run_workers,
    wait_for,
    write_campaign,
)
from tests.testing.cli import finished, on_terminal, run_tentacle, tentacle
from tests.testing.fronts import distance_to_front, hypervolume_2d, non_dominated, twin_truth

F0_HZ = 3.2  # the Dragon Skin twin's f0 (the campaign's frequency is a ratio of it)
KEYS = ("twi", "thrust_mean")
TRIALS = 30


@pytest.fixture(scope="module")
def true_front() -> np.ndarray:
    sweep = [(r * F0_HZ, a) for a in (20.0, 30.0) for r in np.linspace(0.3, 1.2, 25)]
    y = twin_truth("dragonskin", sweep, KEYS)
    return y[non_dominated(y)]


def _check_against_truth(folder: Path, true_front: np.ndarray) -> None:
    done = run_tentacle("results", "pareto", "shared", "--db", f"sqlite:///{folder}/r.db", "--json")
    assert done.returncode == 0, done.stderr
    doc = json.loads(done.stdout)
    settings = [(t["frequency_hz"], float(np.degrees(t["amplitude_rad"]))) for t in doc["front"]]
    assert len(settings) >= 5  # a front, not a point
    found = twin_truth("dragonskin", settings, KEYS)
    lo, span = true_front.min(axis=0), np.ptp(true_front, axis=0)
    norm_true, norm_found = (true_front - lo) / span, (found - lo) / span
    distance = distance_to_front(norm_found, norm_true)
    assert distance.max() <= 0.08, distance
    assert distance.mean() <= 0.04, distance
    ref = np.array([-0.1, -0.1])
    ratio = hypervolume_2d(norm_found, ref) / hypervolume_2d(norm_true, ref)
    assert ratio >= 0.85, ratio
    assert len(doc["hypervolume"]) == TRIALS  # one value after each trial, never falling
    hv = [h["hypervolume"] for h in doc["hypervolume"]]
    assert all(b >= a for a, b in itertools.pairwise(hv))


@pytest.mark.slow
def test_a_two_objective_campaign_finds_the_twins_true_front_on_one_rig(
    tmp_path: Path, true_front: np.ndarray
) -> None:
    path = write_campaign(tmp_path, trials=TRIALS, cycles=3, name="shared", **TWO_OBJECTIVES)
    done = run_tentacle("run", str(path), cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    _check_against_truth(tmp_path, true_front)
    # The table fits a narrow terminal (a real pty 40 columns wide).
    code, shown = on_terminal(
        40, "results", "pareto", "shared", "--db", f"sqlite:///{tmp_path}/r.db"
    )
    assert code == 0, shown
    assert "Pareto set of shared" in shown and "hypervolume" in shown
    assert max(len(line) for line in shown.splitlines()) <= 40


@pytest.mark.slow
def test_three_workers_on_a_two_objective_campaign_find_the_true_front(
    tmp_path: Path, true_front: np.ndarray
) -> None:
    path = write_campaign(
        tmp_path,
        trials=TRIALS,
        cycles=3,
        name="shared",
        **{**TWO_OBJECTIVES, "budget": {"max_trials": TRIALS, "max_concurrent": 3}},
    )
    run_workers(path, tmp_path, timeout=300)
    _check_against_truth(tmp_path, true_front)


@pytest.mark.slow
def test_a_two_objective_campaign_killed_and_resumed_repeats_the_uninterrupted_one(
    tmp_path: Path,
) -> None:
    budget = 9  # five initial trials, then the model's
    (tmp_path / "ref").mkdir()
    (tmp_path / "cut").mkdir()
    ref = write_campaign(tmp_path / "ref", trials=budget, cycles=3, **TWO_OBJECTIVES)
    done = run_tentacle("run", str(ref), cwd=ref.parent)
    assert done.returncode == 0, done.stderr[-3000:]
    path = write_campaign(tmp_path / "cut", trials=budget, cycles=3, **TWO_OBJECTIVES)
    db = path.parent / "r.db"
    proc = tentacle("run", str(path), cwd=path.parent)
    wait_for(lambda: len(rows(db, "status = 'completed'")) >= 6, proc)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert len(rows(db, "status = 'completed'")) < budget  # it really was cut short
    rc, _, err = finished(tentacle("resume", "e2e", "--db", f"sqlite:///{db}", cwd=path.parent))
    assert rc == 0, err[-3000:]
    got, want = final_attempts(db), final_attempts(ref.parent / "r.db")
    assert [[r[k] for k in COMPARED] for r in got] == [[r[k] for k in COMPARED] for r in want]
    assert [decision(r) for r in got] == [decision(r) for r in want]
    assert [r["proposal_phase"] for r in got] == ["initial"] * 5 + ["model"] * 4


def test_results_pareto_of_a_one_objective_campaign_is_refused_naming_it(tmp_path: Path) -> None:
    from orchestrator.store import Store
    from tests.testing.campaign import campaign_yaml
    from tests.testing.refusals import exit_out_err

    with Store.open(f"sqlite:///{tmp_path}/r.db") as store:
        store.create_campaign("one", campaign_yaml(name="one"), "a" * 64, "0.1.0")
    rc, out, err = exit_out_err("results", "pareto", "one", "--db", "sqlite:///r.db", cwd=tmp_path)
    assert rc == 2 and out == "" and "Traceback" not in err
    assert "campaign 'one' has one objective (twi): a Pareto set needs two or more" in err
