"""Two rigs on one campaign that differ: per-rig overrides, cross-checks, the agreement report.

Independent truths: two real ``tentacle run --worker`` subprocesses on two simulated rigs;
one worker's override sets its load cell's ``counts_per_newton`` to 4x the simulated
firmware's true 42,760 counts/N (drivers/calibration.py), so that rig reads every thrust at
1/4 while its pressures (hence its TWI) are untouched. What the workers stored is read back
with sqlite3 directly, and the report is checked against that known factor.
"""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path
from typing import Any

from tests.testing.campaign import campaign_yaml
from tests.testing.cli import finished, tentacle

TRUE_COUNTS_PER_NEWTON = 42_760.0  # the simulated firmware's (drivers.calibration default)
FACTOR = 4.0


def two_rigs(folder: Path, name: str, *, db: Path, **sections: Any) -> Path:
    """``folder/NAME.yaml``: what both campaigns below share, two simulated rigs' space (each
    worker's port is its own), with ``sections`` added."""
    path = folder / f"{name}.yaml"
    text = campaign_yaml(
        name=name,
        rig={"port": "sim://dragonskin?seed=9"},
        search_space={"amplitude_deg": {"values": [20, 30]}},
        database=f"sqlite:///{db}",
        **sections,
    )
    path.write_text(text, encoding="utf-8")
    return path


QUERY = (
    'SELECT t.id, t."index", t.status, t.proposal_phase, t.proposal_json, t.frequency_hz, '
    "t.amplitude_deg, l.worker, l.rig, l.calibration_json FROM trials t "
    'JOIN trial_leases l ON l.trial_id = t.id ORDER BY t."index", t.attempt'
)


def _rows(db: Path) -> list[dict[str, Any]]:
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    con.row_factory = sqlite3.Row
    try:
        return [dict(r) for r in con.execute(QUERY)]
    finally:
        con.close()


def test_two_rigs_one_miscalibrated_the_report_finds_the_factor(tmp_path: Path) -> None:
    db = tmp_path / "r.db"
    tank_b = {"counts_per_newton": FACTOR * TRUE_COUNTS_PER_NEWTON}
    path = two_rigs(
        tmp_path,
        "rigs",
        db=db,
        optimiser={"acquisition": "random", "initial_design": 2, "exploration_ratio": None},
        protocol={"measured_cycles": 4},
        budget={"max_trials": 10, "max_concurrent": 2},
        rigs={
            "cross_check_every": 1,
            "overrides": {
                "tank-a": {"port": "sim://dragonskin?seed=1"},
                "tank-b": {"port": "sim://dragonskin?seed=2", "calibration": {"load": tank_b}},
            },
        },
    )
    procs = [tentacle("run", str(path), "--worker", n, cwd=tmp_path) for n in ("tank-a", "tank-b")]
    for p in procs:
        rc, _, err = finished(p, timeout=120)
        assert rc == 0, err[-3000:]
        assert "Traceback" not in err
    rows = _rows(db)
    assert [r["status"] for r in rows] == ["completed"] * 10  # the budget, cross-checks counted
    # Each lease records the worker's own rig: its override's port and calibration.
    for r in rows:
        cal = json.loads(r["calibration_json"])["load"]["counts_per_newton"]
        if r["worker"] == "tank-b":
            assert (r["rig"], cal) == ("sim://dragonskin?seed=2", FACTOR * TRUE_COUNTS_PER_NEWTON)
        else:
            assert (r["worker"], r["rig"], cal) == ("tank-a", "sim://dragonskin?seed=1", None)
    # A cross-check re-measures, on its own rig, a setting the other rig completed.
    by_id = {r["id"]: r for r in rows}
    checks = [r for r in rows if r["proposal_phase"] == "cross_check"]
    assert len(checks) >= 3
    for c in checks:
        checked = by_id[json.loads(c["proposal_json"])["cross_check"]["trial_id"]]
        assert checked["worker"] != c["worker"] and checked["id"] < c["id"]
        assert (checked["frequency_hz"], checked["amplitude_deg"]) == (
            c["frequency_hz"],
            c["amplitude_deg"],
        )
    rc, out, err = finished(
        tentacle("results", "show", "rigs", "--db", str(db), "--json", cwd=tmp_path)
    )
    assert rc == 0, err
    shown = {(t["index"], t["attempt"]): t["worker"] for t in json.loads(out)["trials"]}
    leased = {}
    for r in rows:
        leased.setdefault((r["index"], 1), r["worker"])  # every slot here ran once
    assert shown == leased  # `results show --json` names the worker each lease records
    rc, out, err = finished(
        tentacle("results", "rigs", "rigs", "--db", str(db), "--json", cwd=tmp_path)
    )
    assert rc == 0, err
    doc = json.loads(out)
    assert [r["worker"] for r in doc["rigs"]] == ["tank-a", "tank-b"]
    assert sum(r["trials_completed"] for r in doc["rigs"]) == 10
    (pair,) = doc["pairs"]
    assert pair["rigs"] == ["tank-a", "tank-b"]
    thrust, twi = pair["metrics"]["thrust_mean_n"], pair["metrics"]["twi"]
    assert thrust["n_pairs"] == twi["n_pairs"] == len(doc["settings"]) >= 3
    # tank-b reads 1/4 of each thrust: relative difference (1/4 - 1) / ((1/4 + 1) / 2) = -1.2.
    assert abs(thrust["ratio_of_means"] - 1 / FACTOR) < 0.06
    assert abs(thrust["mean"] - (-1.2)) < 0.15
    assert thrust["verdict"] == "differ"
    assert twi["verdict"] in ("agree", "offset within tolerance") and abs(twi["mean"]) < 0.02
    assert abs(twi["ratio_of_means"] - 1.0) < 0.03
    rc, out, err = finished(tentacle("results", "rigs", "rigs", "--db", str(db), cwd=tmp_path))
    assert rc == 0, err
    assert "differ" in out and "load.counts_per_newton=171040" in out


def _stored_hash(name: str) -> str:
    """The content hash a shipped checkpoint carries in its own safetensors header (the
    ``tentacle`` JSON document beside the tensors)."""
    from safetensors import safe_open

    path = Path(__file__).resolve().parents[2] / "estimators" / "frozen" / f"{name}.safetensors"
    with safe_open(str(path), "np") as f:
        return str(json.loads(f.metadata()["tentacle"])["content_hash"])


def test_rigs_that_differ_each_model_proposal_is_for_the_rig_that_ran_it(tmp_path: Path) -> None:
    """With ``rigs.differ`` the model's proposals are made for the claiming rig: each stored
    model-phase proposal names the two rigs and, as its target, the worker whose lease ran
    the trial (read from the database, not from the proposer). tank-b scores with its own
    estimator (an override): its leases carry that checkpoint's hash, tank-a's the file's."""
    db = tmp_path / "d.db"
    tank_b = {
        "port": "sim://dragonskin?seed=2",
        "estimator": {"checkpoint": "dragonskin-polynomial"},
    }
    path = two_rigs(
        tmp_path,
        "differ",
        db=db,
        optimiser={"initial_design": 2, "exploration_ratio": None},
        protocol={"measured_cycles": 3},
        budget={"max_trials": 6, "max_concurrent": 2},
        failure_budget=None,
        rigs={
            "differ": True,
            "overrides": {"tank-a": {"port": "sim://dragonskin?seed=1"}, "tank-b": tank_b},
        },
    )
    procs = [tentacle("run", str(path), "--worker", n, cwd=tmp_path) for n in ("tank-a", "tank-b")]
    for p in procs:
        rc, _, err = finished(p, timeout=120)
        assert rc == 0, err[-3000:]
    rows = _rows(db)
    assert [r["status"] for r in rows] == ["completed"] * 6
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        hashes = dict(con.execute("SELECT DISTINCT worker, estimator_hash FROM trial_leases"))
    finally:
        con.close()
    assert hashes == {
        "tank-a": _stored_hash("dragonskin-affine"),
        "tank-b": _stored_hash("dragonskin-polynomial"),
    }
    models = [r for r in rows if r["proposal_phase"] == "model"]
    assert len(models) >= 2
    for r in models:
        proposal = json.loads(r["proposal_json"])
        rigs = proposal["hyperparameters"]["rigs"]
        assert rigs["names"] == ["tank-a", "tank-b"]
        assert rigs["rig"] == r["worker"] == proposal["computed_from"]["rig"]
