"""``results compare``: the twin's prediction beside each trial's measurement.

Independent truths: the twin's own noise-free metric at each stored setting, computed here
from a fresh ``Twin`` of the preset (the prior's for a campaign with ``optimiser.prior``,
the rig port's otherwise), and the measured values the test stored.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from drivers.sim.twin import Twin
from orchestrator.store import Store
from tests.testing import campaign
from tests.testing.cli import run, run_json
from tests.testing.figure_data import CONTINUOUS, add_campaign, campaign_yaml

# (f Hz, A deg, measured tip rad, true tip rad)
TRIALS = [(1.0, 20.0, 0.30, 0.31), (2.0, 18.0, 0.36, 0.35), (3.0, 12.0, 0.28, 0.27)]


def _with_prior(name: str) -> str:
    return campaign.campaign_yaml(
        bare=True,
        name=name,
        rig={"port": "sim://dragonskin?seed=1"},
        search_space=CONTINUOUS,
        objective={"metric": "tip_deflection", "direction": "maximize"},
        protocol={"warmup_cycles": 1, "measured_cycles": 2},
        optimiser={"prior": {"twin": "ecoflex", "points": 8}},
    )


def _tip(preset: str, f_hz: float, a_deg: float) -> float:
    m = Twin.from_preset(preset).true_metrics(
        f_hz, math.radians(a_deg), warmup_cycles=2, measured_cycles=3, sample_rate_hz=250
    )
    return float(m["tip_deflection"])


def test_compare_shows_each_trials_twin_prediction_and_difference(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    db = tmp_path / "c.db"
    with Store.open(f"sqlite:///{db}") as store:
        add_campaign(store, "prior", TRIALS, _with_prior("prior"))
        add_campaign(store, "plain", TRIALS, campaign_yaml("plain"))
    # --optimum: the regret's reference given, so no minutes of twin optimum search.
    args = ("results", "compare", "prior", "plain", "--db", f"sqlite:///{db}")
    doc = run_json(capsys, *args, "--optimum", "25", "--json")
    by_label = {c["label"]: c for c in doc["campaigns"]}
    for label, preset in (("prior", "ecoflex"), ("plain", "dragonskin")):
        c = by_label[label]
        assert c["twin"] == preset
        diffs = []
        for row, (f, a, measured, _true) in zip(c["trials"], TRIALS, strict=True):
            want = _tip(preset, f, a)
            assert row["twin"] == pytest.approx(want, rel=1e-9)
            assert row["twin_difference"] == pytest.approx(measured - want, abs=1e-12)
            diffs.append(measured - want)
        assert c["twin_mean_difference"] == pytest.approx(sum(diffs) / 3, abs=1e-12)
    # The Eco-Flex twin is the wrong one for this Dragon Skin rig: it predicts differently.
    assert by_label["prior"]["trials"][0]["twin"] != by_label["plain"]["trials"][0]["twin"]

    monkeypatch.setenv("COLUMNS", "200")  # wide enough for every column (narrower drops it)
    code, out, err = run(capsys, *args, "--optimum", "25")
    assert code == 0, err
    assert "measured - twin" in out

    code, out, err = run(capsys, *args, "--optimum", "25", "--no-twin", "--json")
    assert code == 0 and '"twin": null' in out
