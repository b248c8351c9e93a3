"""The agreement report's statistics and `tentacle results rigs`, on SQLite and PostgreSQL.

Independent truths: hand-computed means and Student-t intervals (the quantiles written out
from a t table), and campaigns stored through two real workers' claims with scores chosen
so that every difference is known in closed form.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path

import pytest

from orchestrator.reports.rig_agreement import calibration_text, paired_stats, verdict
from orchestrator.store import Store
from orchestrator.store.claims import NewTrial, NoTrial, WorkerInfo
from orchestrator.store.coordination import Coordinator
from tests.testing.campaign import campaign_yaml
from tests.testing.cli import run

# Student's t 97.5 % quantiles in closed form (about 4.303 and 12.71 in a t table): with
# 2 degrees of freedom t_p = (2p - 1) / sqrt(2 p (1 - p)); with 1, t_p = tan(pi (p - 1/2)).
T_975_DOF2 = 0.95 / math.sqrt(2 * 0.975 * 0.025)
T_975_DOF1 = math.tan(math.pi * 0.475)

CAMPAIGN = campaign_yaml(
    bare=True,
    name="pair",
    rig={"port": "sim://dragonskin?seed=1"},
    search_space={"frequency": {"min": 1.0, "max": 3.0}},
    budget={"max_trials": 10, "max_concurrent": 2},
)


def test_differences_1_2_3_give_mean_2_and_the_t_interval() -> None:
    got = paired_stats([1.0, 2.0, 3.0], tolerance=5.0)
    half = T_975_DOF2 * 1.0 / math.sqrt(3)  # sd of 1, 2, 3 is 1
    assert got["n_pairs"] == 3 and got["mean"] == 2.0 and got["sd"] == pytest.approx(1.0)
    assert got["ci95"] == pytest.approx([2.0 - half, 2.0 + half], rel=1e-12)
    assert got["verdict"] == "agree"  # contains 0, |2| < 5
    assert paired_stats([1.0, 2.0, 3.0], tolerance=1.0)["verdict"] == "inconclusive"


def test_two_differences_use_one_degree_of_freedom() -> None:
    got = paired_stats([0.5, 0.7], tolerance=0.1)
    sd = math.sqrt(2 * 0.1**2)  # deviations +-0.1 from 0.6, over n - 1 = 1
    half = T_975_DOF1 * sd / math.sqrt(2)
    assert got["ci95"] == pytest.approx([0.6 - half, 0.6 + half], rel=1e-9)
    assert got["ci95"][0] < 0 < got["ci95"][1]  # +-1.27: it contains 0, though |0.6| > 0.1
    assert got["verdict"] == "inconclusive"


def test_verdicts() -> None:
    assert verdict(-0.7, -0.5, 0.1) == "differ"
    assert verdict(0.01, 0.03, 0.05) == "offset within tolerance"
    assert verdict(0.01, 0.06, 0.05) == "differ"  # reaches past the tolerance
    assert verdict(-0.01, 0.01, 0.05) == "agree"
    assert verdict(-0.2, 0.4, 0.05) == "inconclusive"
    # A mean near 0 is not an agreement when the interval reaches past the tolerance (two
    # pairs of thrusts from a walk-through: -1.7 % in [-84 %, +80 %] against 10 %).
    assert verdict(-0.838, 0.804, 0.10) == "inconclusive"
    assert verdict(-0.05, 0.01, 0.05) == "inconclusive"  # touches the tolerance
    assert paired_stats([0.3], 0.05) == {
        "n_pairs": 1,
        "mean": 0.3,
        "sd": None,
        "ci95": None,
        "tolerance": 0.05,
        "verdict": "too few pairs",
    }
    assert paired_stats([], 0.05)["verdict"] == "too few pairs"


def test_calibration_text_names_only_what_is_overridden() -> None:
    cal = {"load": {"counts_per_newton": 85520.0, "offset_counts": None}, "servo": {}}
    assert calibration_text(cal) == "load.counts_per_newton=85520"
    assert calibration_text({"load": {"counts_per_newton": None}}) == "defaults"


# ------------------------------------------------------------------ a stored campaign

# (f Hz, A deg) -> (twi, tip deflection rad, thrust N) as rig "a" measures it; rig "b" reads
# TWI + [0.01, 0, -0.01], the same tip deflection + 0.1 rad at the last, half the thrust.
SETTINGS = [(1.0, 10.0), (2.0, 20.0), (3.0, 30.0)]
A = [(0.5, 0.2, 0.02), (0.6, 0.3, 0.04), (0.7, 0.4, 0.06)]
B = [(0.51, 0.2, 0.01), (0.6, 0.3, 0.02), (0.69, 0.5, 0.03)]


def _scores(v: tuple[float, float, float]) -> dict[str, float]:
    return {"twi": v[0], "tip_deflection_rad": v[1], "thrust_mean_n": v[2]}


def _run_rig(url: str, cid: int, info: WorkerInfo, values: Sequence[tuple[float, float, float]]):
    with Store.open(url) as store:
        worker = Coordinator(store, cid, info)
        worker.join()
        for (f, a), v in zip(SETTINGS, values, strict=True):

            def choose(trials: Sequence, running: Sequence, f=f, a=a) -> NewTrial | NoTrial:
                index = max((t.index for t in trials), default=-1) + 1
                return NewTrial(index, f, a, None, 0.0, {"phase": "random", "acquisition": "r"})

            got = worker.claim(choose)
            assert not isinstance(got, NoTrial)
            store.finish_trial(got.trial_id, "completed", objective=v[0], scores=_scores(v))
            worker.finished()
        worker.leave()


def _stored(url: str) -> None:
    with Store.open(url) as store:
        cid = store.create_campaign("pair", CAMPAIGN, "h", "0.1.0").id
    cal_b = {"load": {"counts_per_newton": 85520.0, "offset_counts": None}}
    _run_rig(url, cid, WorkerInfo("a", rig="/dev/ttyA", rig_identity="fw 1", calibration={}), A)
    info_b = WorkerInfo("b", rig="/dev/ttyB", calibration=cal_b, estimator_hash="e" * 64)
    _run_rig(url, cid, info_b, B)


def test_the_report_on_both_backends(store_url: str, capsys: pytest.CaptureFixture[str]) -> None:
    _stored(store_url)
    code, out, err = run(capsys, "results", "rigs", "pair", "--db", store_url, "--json")
    assert code == 0, err
    doc = json.loads(out)
    rigs = {r["worker"]: r for r in doc["rigs"]}
    assert rigs["a"]["port"] == "/dev/ttyA" and rigs["a"]["rig_identity"] == "fw 1"
    assert rigs["b"]["calibration"]["load"]["counts_per_newton"] == 85520.0
    assert rigs["b"]["estimator_hash"] == "e" * 64
    assert [rigs[n]["trials_completed"] for n in "ab"] == [3, 3]
    assert rigs["a"]["best_twi"] == 0.7 and rigs["b"]["best_twi"] == 0.69
    assert [s["amplitude_rad"] for s in doc["settings"]] == pytest.approx(
        [math.radians(a) for _, a in SETTINGS]
    )
    (pair,) = doc["pairs"]
    twi = pair["metrics"]["twi"]
    assert twi["differences"] == pytest.approx([0.01, 0.0, -0.01], abs=1e-12)
    half = T_975_DOF2 * 0.01 / math.sqrt(3)
    assert twi["ci95"] == pytest.approx([-half, half], abs=1e-12)
    assert twi["verdict"] == "agree"
    tip = pair["metrics"]["tip_deflection_rad"]  # radians in JSON
    assert tip["mean"] == pytest.approx(0.1 / 3) and tip["tolerance"] == math.radians(2)
    thrust = pair["metrics"]["thrust_mean_n"]
    # b reads half: relative difference (0.5 - 1) / 0.75 = -2/3 at every setting, sd 0.
    assert thrust["differences"] == pytest.approx([-2 / 3] * 3)
    assert thrust["ratio_of_means"] == pytest.approx(0.5)
    assert thrust["verdict"] == "differ"
    assert doc["hint"] is None
    code, out, err = run(capsys, "results", "rigs", "pair", "--db", store_url)
    assert code == 0, err
    text = " ".join(out.split())
    assert "load.counts_per_newton=85520" in text and "differ" in text
    assert "-66.7 %" in text  # the thrust's mean relative difference, in per cent
    assert "5.73" in text  # the tip's 0.1 rad difference at 30 deg, shown in degrees
    # The agreement table: each value under its own header (read back cell by cell).
    lines = out.splitlines()
    top = next(i for i, line in enumerate(lines) if "mean d" in line and "verdict" in line)
    headers = [h.strip() for h in lines[top].strip("┃").split("┃")]
    table = {}
    for line in lines[top + 2 :]:
        if not line.startswith("│"):
            break
        cells = dict(zip(headers, (c.strip() for c in line.strip("│").split("│")), strict=True))
        table[cells["metric"]] = cells
    assert table["thrust (%)"]["mean d"] == "-66.7 %"
    assert table["thrust (%)"]["verdict"] == "differ"
    assert table["TWI"]["verdict"] == "agree" and table["TWI"]["n"] == "3"
    assert table["tip (deg)"]["mean d"] == "1.91"  # 0.1/3 rad in degrees


@pytest.mark.parametrize("cross_check_every", [None, 3])
def test_one_pair_of_measurements_is_too_few(
    cross_check_every: int | None, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The hint asks to set rigs.cross_check_every only when the campaign file has not."""
    url = f"sqlite:///{tmp_path / 'r.db'}"
    campaign = CAMPAIGN
    if cross_check_every is not None:
        campaign += f"rigs: {{cross_check_every: {cross_check_every}}}\n"
    with Store.open(url) as store:
        cid = store.create_campaign("pair", campaign, "h", "0.1.0").id
    _run_rig(url, cid, WorkerInfo("a"), A)
    global SETTINGS
    saved, SETTINGS = SETTINGS, SETTINGS[:1]
    try:
        _run_rig(url, cid, WorkerInfo("b"), B[:1])
    finally:
        SETTINGS = saved
    code, out, err = run(capsys, "results", "rigs", "pair", "--db", url, "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert doc["pairs"][0]["metrics"]["twi"]["verdict"] == "too few pairs"
    if cross_check_every is None:
        assert "set rigs.cross_check_every" in doc["hint"]
    else:
        assert "set rigs.cross_check_every" not in doc["hint"]
        assert "rigs.cross_check_every: 3" in doc["hint"] and "more trials" in doc["hint"]
    code, out, err = run(capsys, "results", "rigs", "pair", "--db", url)  # the table's hint
    assert code == 0, err
    assert (" ".join(doc["hint"].split())) in " ".join(out.split())


def test_bad_input_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    url = f"sqlite:///{tmp_path / 'r.db'}"
    with Store.open(url) as store:
        store.create_campaign("pair", CAMPAIGN, "h", "0.1.0")
    code, _, err = run(capsys, "results", "rigs", "pear", "--db", url)
    assert code == 2 and "no campaign named 'pear'" in err and "did you mean 'pair'" in err
    assert "Traceback" not in err
    code, _, err = run(capsys, "results", "rigs", "pair", "--db", str(tmp_path / "none.db"))
    assert code == 2 and "none.db" in " ".join(err.split()) and "Traceback" not in err
    code, out, err = run(capsys, "results", "rigs", "pair", "--db", url)
    assert code == 0 and "no trial was run by a worker" in out
