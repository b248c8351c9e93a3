"""`tentacle results best --model`: the best by the model of a stored campaign.

The database is filled through the Store with trials of a closed-form surface (the tip
deflection, in rad, of a known maximiser and maximum) plus seeded noise, so the checks
compare the CLI's answer with that surface: the setting near its maximiser, the interval
covering its maximum, the best measured trial the largest stored value, and the table's
numbers the JSON's in degrees (180/pi, the display unit of angles).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from orchestrator.console.number_format import num
from orchestrator.store import Store
from tests.testing.cli import on_terminal, run

YAML = """\
name: {name}
tentacle: {{material: dragonskin}}
rig: {{port: /dev/ttyACM0}}
search_space:
  frequency: {{min: 0.5, max: 4.5}}
  amplitude_deg: {{min: 5, max: 30}}
objective: {{metric: tip_deflection, direction: maximize}}
"""
PEAK_U = (0.6, 0.35)  # the maximiser in the unit square of the space
PEAK_RAD = 0.4


def unit(f: float, a: float) -> tuple[float, float]:
    return (f - 0.5) / 4.0, (a - 5.0) / 25.0


def tip(f: float, a: float) -> float:
    u1, u2 = unit(f, a)
    return PEAK_RAD - 1.2 * (u1 - PEAK_U[0]) ** 2 - 1.0 * (u2 - PEAK_U[1]) ** 2


def fill(store: Store, name: str, n: int, yaml: str | None = None) -> list[float]:
    c = store.create_campaign(name, yaml or YAML.format(name=name), "c" * 64, "0.1.0")
    rng = np.random.default_rng(3)
    values = []
    for i in range(n):
        f, a = float(rng.uniform(0.5, 4.5)), float(rng.uniform(5, 30))
        value = tip(f, a) + float(rng.normal(0, 0.01))
        tid = store.begin_trial(c.id, i, f, a, f / 3.2, {"phase": "initial"})
        scores = {"twi": 0.5, "tip_deflection_rad": value, "thrust_mean_n": 0.01}
        store.finish_trial(tid, "completed", scores=scores, objective=value)
        values.append(value)
    return values


@pytest.fixture(scope="module")
def db(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[float]]:
    path = tmp_path_factory.mktemp("best-model") / "results.db"
    with Store.open(f"sqlite:///{path}") as store:
        values = fill(store, "bump", 30)
        fill(store, "one", 1)
        fill(store, "broken", 3, "name: broken\n")  # no longer a valid campaign file
    return path, values


def best_json(capsys: pytest.CaptureFixture[str], db: Path, name: str) -> dict:
    code, out, err = run(capsys, "results", "best", name, "--model", "--db", str(db), "--json")
    assert code == 0, err
    return json.loads(out)


def test_json_gives_the_model_best_near_the_known_maximiser(
    capsys: pytest.CaptureFixture[str], db: tuple[Path, list[float]]
) -> None:
    path, values = db
    doc = best_json(capsys, path, "bump")
    model = doc["best_by_model"]["model"]
    f, a = model["frequency_hz"], math.degrees(model["amplitude_rad"])
    assert math.dist(unit(f, a), PEAK_U) < 0.12
    assert model["ci_low"] <= PEAK_RAD <= model["ci_high"]
    assert model["ci_low"] <= tip(f, a) <= model["ci_high"]
    assert model["ci_low"] < model["posterior_mean"] < model["ci_high"]
    measured = doc["best_by_model"]["measured"]
    assert measured["index"] == int(np.argmax(values)) == doc["best"]["index"]
    assert measured["objective"] == max(values)
    observed = doc["best_by_model"]["observed"]
    assert observed["objective"] == values[observed["index"]]
    assert doc["best_by_model"]["credibility"] == 0.95
    assert doc["best_by_model"]["fitted_on"] == 30
    assert {"ci_low", "ci_high", "distance_unit"} <= set(doc["units"])


@pytest.mark.parametrize("columns", [60, 200])
def test_the_table_shows_the_json_numbers_in_degrees(
    capsys: pytest.CaptureFixture[str], db: tuple[Path, list[float]], columns: int
) -> None:
    path, _ = db
    model = best_json(capsys, path, "bump")["best_by_model"]["model"]
    code, text = on_terminal(columns, "results", "best", "bump", "--model", "--db", str(path))
    assert code == 0, text
    flat = " ".join(text.split())
    assert "best by the model" in flat and "best observed" in flat
    for rad in (model["posterior_mean"], model["ci_low"], model["ci_high"]):
        assert num(rad * 180 / math.pi, 4) in flat
    assert num(model["frequency_hz"], 4) in flat


def test_one_trial_is_too_few_and_a_broken_file_is_refused(
    capsys: pytest.CaptureFixture[str], db: tuple[Path, list[float]]
) -> None:
    path, _ = db
    assert best_json(capsys, path, "one")["best_by_model"] is None
    code, out, _ = run(capsys, "results", "best", "one", "--model", "--db", str(path))
    assert code == 0 and "the model needs two completed trials" in " ".join(out.split())
    code, out, err = run(capsys, "results", "best", "broken", "--model", "--db", str(path))
    assert code == 2 and out == ""
    assert "no longer validates" in err and "Traceback" not in err


def test_an_excluded_trial_is_forgotten_as_if_never_measured(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    """`results exclude` of the best measured trial: the model's best is the one of a
    database that never held that trial (the same trials, written without it)."""
    kept = tmp_path / "kept.db"
    with Store.open(f"sqlite:///{kept}") as store:
        values = fill(store, "bump", 12)
    top = int(np.argmax(values))
    code, _out, err = run(
        capsys, "results", "exclude", "bump", str(top), "--reason", "a bubble", "--db", str(kept)
    )
    assert code == 0, err
    without = tmp_path / "without.db"
    with Store.open(f"sqlite:///{without}") as store:
        c = store.create_campaign("bump", YAML.format(name="bump"), "c" * 64, "0.1.0")
        rng = np.random.default_rng(3)  # the same draws as fill(), the best one not stored
        for i in range(12):
            f, a = float(rng.uniform(0.5, 4.5)), float(rng.uniform(5, 30))
            value = tip(f, a) + float(rng.normal(0, 0.01))
            if i == top:
                continue
            tid = store.begin_trial(c.id, i, f, a, f / 3.2, {"phase": "initial"})
            scores = {"twi": 0.5, "tip_deflection_rad": value, "thrust_mean_n": 0.01}
            store.finish_trial(tid, "completed", scores=scores, objective=value)
    excluded, never = best_json(capsys, kept, "bump"), best_json(capsys, without, "bump")
    assert excluded["best_by_model"]["model"] == never["best_by_model"]["model"]
    assert excluded["best_by_model"]["fitted_on"] == never["best_by_model"]["fitted_on"] == 11
    assert excluded["best_by_model"]["measured"]["index"] != top
