"""Which estimator a campaign scores with: its tentacle's by default, another one only when
the file says so, and a campaign stored before the default followed the material keeps
the estimator its trials were scored with. Against the real CLI, the twin and the store."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from drivers.sim.twin import Twin
from drivers.sim.twin_metrics import twi_key
from estimators.checkpoint import load_checkpoint
from estimators.shipped import FROZEN_DIR
from orchestrator.config import parse_campaign
from orchestrator.errors import UserInputError
from orchestrator.store import Store
from tests.testing.campaign import DEFAULT, campaign_yaml
from tests.testing.cli import run

PROTOCOL = {"warmup_cycles": 1, "measured_cycles": 3}


def _text(
    estimator: dict[str, object] | None = None, *, trials: int = 1, **tentacle: object
) -> str:
    return campaign_yaml(
        bare=True,
        name="eco",
        tentacle={"material": "ecoflex", **tentacle},
        rig={"port": "sim://ecoflex?seed=1", "sample_rate_hz": 500},
        search_space={
            "frequency": {"min": 0.5, "max": 0.6, "unit": "ratio"},
            "amplitude_deg": {"values": [20]},
        },
        optimiser={"acquisition": "random", "seed": 1},
        protocol=DEFAULT["protocol"] | {"measured_cycles": 3},
        budget={"max_trials": trials},
        estimator=estimator,
    )


def _file(
    tmp_path: Path,
    estimator: dict[str, object] | None = None,
    *,
    trials: int = 1,
    **tentacle: object,
) -> Path:
    path = tmp_path / "eco.yaml"
    path.write_text(_text(estimator, trials=trials, **tentacle), encoding="utf-8")
    return path


def _hash(name: str) -> str:
    return load_checkpoint(FROZEN_DIR / f"{name}.safetensors").content_hash


def _trials(db: Path) -> list:
    store = Store.open(f"sqlite:///{db}", create=False, readonly=True)
    try:
        record = store.get_campaign("eco")
        assert record is not None
        return list(store.trials(record.id))
    finally:
        store.close()


def _completed(db: Path) -> list:
    """The completed trials (one the loaded host let fail is re-run at its index)."""
    return [t for t in _trials(db) if t.status == "completed"]


def test_an_ecoflex_campaign_naming_no_estimator_scores_with_the_ecoflex_one(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    file, db = _file(tmp_path), tmp_path / "r.db"
    code, out, err = run(capsys, "check", str(file), "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert Path(doc["estimator"]).name == "ecoflex-affine.safetensors"
    assert doc["estimator_hash"] == _hash("ecoflex-affine") and doc["warnings"] == []
    code, _, err = run(capsys, "run", str(file), "--db", f"sqlite:///{db}")
    assert code == 0, err
    (trial,) = _completed(db)
    assert trial.estimator_hash == _hash("ecoflex-affine")
    # The score is the tentacle's: the twin's own TWI of this setting, to within what the
    # estimator is known to reach on its material (0.003 over six settings, docs/estimator.md).
    truth = Twin.from_preset("ecoflex").true_metrics(
        trial.frequency_hz, math.radians(trial.amplitude_deg), **PROTOCOL
    )[twi_key("angle", "lab", "affine")]
    assert trial.twi == pytest.approx(truth, abs=0.01)


def test_an_estimator_of_another_material_is_refused_by_check_and_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    file, db = _file(tmp_path, {"checkpoint": "dragonskin-affine"}), tmp_path / "r.db"
    for argv in (["check", str(file)], ["run", str(file), "--db", f"sqlite:///{db}"]):
        code, _, err = run(capsys, *argv)
        assert code == 2, err
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error:"), err
        assert "Traceback" not in err
        words = " ".join(err.split())  # whatever the terminal width
        assert "estimator.checkpoint: dragonskin-affine was trained on dragonskin" in words
        assert "tentacle.material is ecoflex" in words and "allow_other_material" in words
    assert not db.exists()  # refused before anything was written


def test_another_material_allowed_by_the_file_is_warned_about_by_check_and_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    estimator = {"checkpoint": "dragonskin-affine", "allow_other_material": True}
    file, db = _file(tmp_path, estimator), tmp_path / "r.db"
    code, out, err = run(capsys, "check", str(file), "--json")
    assert code == 0, err
    (warning,) = json.loads(out)["warnings"]
    assert "trained on dragonskin" in warning and "tentacle.material is ecoflex" in warning
    code, _, err = run(capsys, "check", str(file))
    assert code == 0 and "warning: estimator dragonskin-affine was trained on" in " ".join(
        err.split()
    )
    code, _, err = run(capsys, "run", str(file), "--db", f"sqlite:///{db}")
    assert code == 0, err
    assert "warning:" in err and "trained on dragonskin" in " ".join(err.split())
    (trial,) = _completed(db)
    assert trial.estimator_hash == _hash("dragonskin-affine")  # as the file asked


def test_an_estimator_of_another_length_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    file = _file(tmp_path, length_mm=300)
    code, _, err = run(capsys, "check", str(file))
    assert code == 2
    words = " ".join(err.split())
    assert "ecoflex-affine was trained on a 220 mm tentacle" in words
    assert "tentacle.length_mm is 300 mm" in words


def test_a_material_without_a_shipped_estimator_must_name_one() -> None:
    text = _text(material="other", f0_hz=2.0)
    with pytest.raises(UserInputError, match=r"eco.yaml:\d+: estimator.checkpoint: required"):
        parse_campaign(text, "eco.yaml")


def _legacy_campaign(file: Path, db: Path) -> str:
    """An ecoflex campaign without `estimator:`, started when that meant dragonskin-affine:
    the store holds what the older code wrote (the file, the estimator, a scored trial)."""
    legacy = _hash("dragonskin-affine")
    store = Store.open(f"sqlite:///{db}")
    try:
        cid = store.create_campaign(
            "eco", file.read_text(encoding="utf-8"), "old", "0.1.0", estimator_hash=legacy
        ).id
        tid = store.begin_trial(cid, 0, 1.4, 20.0, None, None)
        scores = {"twi": 0.3, "field": "angle", "frame": "lab"}
        store.finish_trial(tid, "completed", scores=scores, objective=0.3, estimator_hash=legacy)
    finally:
        store.close()
    return legacy


@pytest.mark.parametrize("how", [["--resume"], ["--worker", "a"]], ids=["resume", "worker"])
def test_a_campaign_stored_before_the_default_followed_the_material_keeps_its_estimator(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], how: list[str]
) -> None:
    file, db = _file(tmp_path, trials=2), tmp_path / "r.db"
    legacy = _legacy_campaign(file, db)
    code, _, err = run(capsys, "run", str(file), *how, "--db", f"sqlite:///{db}")
    assert code == 0, err
    resumed = [t for t in _completed(db) if t.index == 1]
    assert len(resumed) == 1
    assert resumed[0].estimator_hash == legacy  # not two estimators in one campaign
    assert "keeps scoring with it" in " ".join(err.split())
