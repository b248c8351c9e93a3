"""A campaign with a twin prior (``optimiser.prior``) end to end on the simulated rig.

Independent truths: the database read with Python's ``sqlite3``, a real ``kill -9`` and the
campaign that never stopped (resume must repeat it proposal for proposal), the preset file
written by drivers/sim/preset_file.py, and exit statuses and messages for bad input.
"""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import pytest

from drivers.sim.preset_file import PresetFile, write_preset_file
from tests.testing.campaign import (
    COMPARED,
    decision,
    final_attempts,
    rows,
    wait_for,
    write_campaign,
)
from tests.testing.cli import finished, run, tentacle

PRIOR = {"twin": "fitted.yaml", "points": 8}


def _fitted(folder: Path) -> Path:
    """A fitted preset next to the campaign file (a few % off the rig's Dragon Skin)."""
    path = folder / "fitted.yaml"
    preset = PresetFile(
        format="tentacle-twin-preset",
        version=1,
        material="fitted",
        base="dragonskin",
        params={"f0_hz": 3.3, "drag_coefficient": 2.9},
    )
    write_preset_file(path, preset)
    return path


def _spec(folder: Path) -> Path:
    _fitted(folder)
    return write_campaign(folder, trials=5, cycles=3, optimiser={"prior": PRIOR})


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One uninterrupted campaign with the prior, run in this process."""
    from orchestrator.campaign.runner import run_file
    from orchestrator.console.display import CampaignDisplay

    folder = tmp_path_factory.mktemp("reference")
    with open(os.devnull, "w") as sink:
        outcome = run_file(_spec(folder), display=CampaignDisplay(stream=sink, live=False))
    assert outcome.exit_code == 0, outcome.stop_reason
    return folder / "r.db"


def test_a_campaign_with_a_prior_records_the_model_and_correlation(reference: Path) -> None:
    trials = rows(reference)
    assert [r["proposal_phase"] for r in trials] == ["initial"] * 3 + ["model"] * 2
    for r in trials[3:]:
        prior = json.loads(str(r["proposal_json"]))["hyperparameters"]["prior"]
        assert prior["twin"] == "fitted.yaml" and prior["points"] == 8
        assert prior["model"] in ("multitask", "plain")
        assert 0.0 <= prior["correlation"] <= 1.0
        # A twin a few % off the rig is related to it: the multi-task model is used.
        assert prior["model"] == "multitask" and prior["correlation"] >= 0.5


def test_kill9_then_resume_with_a_prior_repeats_every_proposal(
    reference: Path, tmp_path: Path
) -> None:
    path = _spec(tmp_path)
    db = tmp_path / "r.db"
    proc = tentacle("run", str(path), cwd=tmp_path)
    wait_for(lambda: len(rows(db, "status = 'completed'")) >= 4, proc)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert len(rows(db, "status = 'completed'")) < 5  # killed before the end

    rc, _, err = finished(tentacle("resume", "e2e", "--db", f"sqlite:///{db}", cwd=tmp_path))
    assert rc == 0, err[-3000:]
    got, want = final_attempts(db), final_attempts(reference)
    assert [[r[k] for k in COMPARED] for r in got] == [[r[k] for k in COMPARED] for r in want]
    assert [decision(r) for r in got] == [decision(r) for r in want]


def test_bad_priors_exit_2_naming_the_field_and_write_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cases = [
        ({"twin": "missing.yaml"}, "optimiser.prior.twin", "cannot read it"),
        ({"twin": "rubber"}, "optimiser.prior.twin", "twin preset file (.yaml"),
        ({"twin": "dragonskin", "points": 2}, "optimiser.prior.points", "4"),
        ({"twin": "dragonskin", "min_correlation": 1.5}, "optimiser.prior.min_correlation", "1"),
    ]
    for prior, where, words in cases:
        spec = write_campaign(tmp_path, optimiser={"prior": prior})
        for command in ("check", "run"):
            code, _out, err = run(capsys, command, str(spec))
            assert code == 2, (prior, err)
            assert where in err and words in err and "Traceback" not in err, err
    spec = write_campaign(
        tmp_path, optimiser={"prior": {"twin": "dragonskin"}, "acquisition": "random"}
    )
    code, _out, err = run(capsys, "check", str(spec))
    assert code == 2 and "optimiser.prior" in err and "model acquisition" in err
    spec = write_campaign(
        tmp_path,
        optimiser={"prior": {"twin": "dragonskin"}, "acquisition": None},
        objective=None,
        extra="objectives: [{metric: twi, direction: maximize}, "
        "{metric: thrust, direction: maximize}]\n",
    )
    code, _out, err = run(capsys, "check", str(spec))
    assert code == 2 and "optimiser.prior" in err and "one objective" in err, err
    assert not (tmp_path / "r.db").exists()
