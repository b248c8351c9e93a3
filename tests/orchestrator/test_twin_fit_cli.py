"""``tentacle twin fit`` end to end: a campaign on a hidden rig (``sim://hidden.yaml``, a
Dragon Skin twin with stiffness, drag and servo lag perturbed), the fit from its stored
trials, and the fitted preset run as a first-class twin (a campaign on ``sim://fitted.yaml``
and ``tentacle twin sweep --preset``); a preset file through ``tentacle twin dataset`` and a
campaign on the compiled firmware (``simavr://hidden.yaml``). The truth is the hidden
preset's values and the hidden twin's own noise-free metrics; bad preset files exit 2
naming the field."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from drivers.sim.twin import Twin
from tests.testing.campaign import rows, write_campaign
from tests.testing.cli import run, run_json, run_tentacle
from tests.testing.cosim import require_simavr

HIDDEN = {"f0_hz": 2.4, "drag_coefficient": 3.6, "servo_gain_per_s": 320.0}  # x0.75 x1.2 /1.28


def _preset(path: Path, params: dict[str, float], **more: object) -> Path:
    doc = {"format": "tentacle-twin-preset", "version": 1, "material": "hidden"}
    path.write_text(yaml.safe_dump({**doc, "base": "dragonskin", "params": params, **more}))
    return path


def _campaign(folder: Path, name: str, preset: Path) -> None:
    spec = write_campaign(
        folder,
        trials=4,
        cycles=3,
        name=name,
        file=f"{name}.yaml",
        rig={"port": f"sim://{preset}?seed=3"},
    )
    done = run_tentacle("run", str(spec), cwd=folder)
    assert done.returncode == 0, done.stderr


def test_fit_recovers_a_hidden_rig_and_runs_as_a_preset(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    hidden = _preset(tmp_path / "hidden.yaml", HIDDEN)
    _campaign(tmp_path, "hid", hidden)
    out = tmp_path / "fitted.yaml"
    db = str(tmp_path / "r.db")
    report = run_json(capsys, "twin", "fit", "--db", db, "--campaign", "hid", "--out", str(out))
    assert report["recordings"] == 4
    fitted = {p["name"]: p for p in report["parameters"]}
    for name, truth in HIDDEN.items():
        assert fitted[name]["identifiable"]
        assert fitted[name]["fitted"] == pytest.approx(truth, rel=0.05), name
    doc = yaml.safe_load(out.read_text())
    assert doc["base"] == "dragonskin" and doc["material"] == "fitted"
    assert set(HIDDEN) <= set(doc["params"]) and set(doc["uncertainty"]) == set(doc["params"])

    sweep = run_json(
        capsys, "twin", "sweep", "--preset", str(out), "--amplitudes", "20", "--ratios", "0.45"
    )
    assert sweep["f0_hz"] == pytest.approx(HIDDEN["f0_hz"], rel=0.05)
    (row,) = sweep["rows"]
    want = Twin.from_preset(str(hidden)).true_metrics(row["frequency_hz"], row["amplitude_rad"])
    assert row["twi"] == pytest.approx(want["twi"], abs=0.01)
    assert row["thrust_mean_n"] == pytest.approx(want["thrust_mean"], rel=0.05)

    _campaign(tmp_path, "again", out)
    trials = rows(tmp_path / "r.db", "status = 'completed'")
    assert len([t for t in trials if t["campaign_id"] == 2]) == 4


def test_bad_preset_files_exit_2_naming_the_field(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cases = {
        "unknown.yaml": ({"stiffness": 1.0}, "params: Value error, 'stiffness' is not a numeric"),
        "negative.yaml": ({"f0_hz": -1.0}, "TwinParams.f0_hz must be > 0"),
        "text.yaml": ({"f0_hz": "stiff"}, "field params.f0_hz"),
    }
    for file, (params, words) in cases.items():
        path = _preset(tmp_path / file, params)  # type: ignore[arg-type]
        code, _out, err = run(capsys, "twin", "sweep", "--preset", str(path))
        assert code == 2 and words in err and str(path) in err and "Traceback" not in err
    bad_base = _preset(tmp_path / "base.yaml", {}, base="rubber")
    spec = write_campaign(tmp_path, rig={"port": f"sim://{bad_base}?seed=3"})
    code, _out, err = run(capsys, "check", str(spec))
    assert code == 2 and "field base" in err and "rig.port" in err
    code, _out, err = run(
        capsys, "twin", "fit", "--db", str(tmp_path / "none.db"), "--campaign", "x",
        "--out", str(tmp_path / "no" / "fit.yaml"),
    )  # fmt: skip
    assert code == 2 and "folder" in err
    assert not list(tmp_path.glob("*.tmp"))


def test_a_preset_file_makes_a_dataset_and_drives_the_cosimulation(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from estimators.dataset import load_dataset

    hidden = _preset(tmp_path / "hidden.yaml", HIDDEN)
    out = tmp_path / "ds.npz"
    args = ("--material", str(hidden), "--duration", "2", "--out", str(out))
    assert run_json(capsys, "twin", "dataset", *args)["samples"] == 2000
    ds = load_dataset(out)
    assert ds.material == "hidden"
    assert ds.provenance["twin_params"]["f0_hz"] == HIDDEN["f0_hz"]

    require_simavr()
    spec = write_campaign(
        tmp_path,
        trials=2,
        cycles=3,
        name="avr",
        rig={
            "port": f"simavr://{hidden}?seed=3",
            "baud": 1000000,
            "sample_rate_hz": 1000,
            "calibration": {"pressure": {"adc_bits": 10}},
            "timeouts": {"read_s": 2.0},
        },
        search_space={"frequency": {"values": [0.6, 0.9], "unit": "ratio"}},
    )
    done = run_tentacle("run", str(spec), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert len(rows(tmp_path / "r.db", "status = 'completed'")) == 2
