"""`tentacle results ...`: JSON shapes, exit statuses, exports read back, plots, rescore.

The database is filled through the Store with trials whose numbers the test chose, so every
check compares the CLI's output with values known here (not with the CLI's own code).
"""

from __future__ import annotations

import json
import math
import re
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from drivers.recording import GroundTruth
from orchestrator.reports.write import fig5_series
from orchestrator.store import Store
from tests.testing.campaign import campaign_yaml
from tests.testing.cli import run, run_json, run_tentacle
from tests.testing.figure_data import TWIN_TRIALS, TWIN_YAML, AffineShape, recording

ROOT = Path(__file__).resolve().parents[2]

BENCH_YAML = campaign_yaml(
    bare=True,
    name="bench",
    tentacle={"material": "ecoflex"},
    rig={"port": "/dev/ttyACM0"},
    search_space={"frequency": {"min": 1, "max": 7}, "amplitude_deg": {"values": [20]}},
    objective={"metric": "tip_deflection", "direction": "minimize"},
)

F0 = 3.2


@pytest.fixture(scope="module")
def db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("results") / "results.db"
    with Store.open(f"sqlite:///{path}") as store:
        c = store.create_campaign("twin-run", TWIN_YAML, "a" * 64, "0.1.0")
        for i, (f, a, twi, tip, thrust) in enumerate(TWIN_TRIALS):
            tid = store.begin_trial(
                c.id, i, f, a, f / F0, {"phase": "initial", "fit_seconds": 0.5 * i}
            )
            gt = GroundTruth(
                t_s=np.arange(5) / 60.0,
                q=np.zeros((5, 2)),
                poly_c=np.zeros((5, 3)),
                base_angle_rad=np.zeros(5),
                twi=twi + 0.01,
                tip_deflection_rad=tip + 0.02,
                thrust_mean_n=thrust,
            )
            rec = recording(f, a, i, gt)
            store.finish_trial(
                tid,
                "completed",
                recording=rec,
                shape=AffineShape(rec),
                scores={"twi": twi, "tip_deflection_rad": tip, "thrust_mean_n": thrust},
                objective=twi,
                estimator_hash="e" * 64,
            )
        failed = store.begin_trial(c.id, 6, 4.0, 30.0, 4.0 / F0, {"phase": "model"})
        store.finish_trial(failed, "failed", reason="stall: no frame for 0.5 s")
        store.begin_trial(c.id, 7, 2.0, 10.0, 2.0 / F0, {"phase": "model"})  # left running
        b = store.create_campaign("bench", BENCH_YAML, "b" * 64, "0.1.0")
        for i, (f, tip) in enumerate([(1.0, 0.2), (3.0, 0.05), (5.0, 0.4)]):
            tid = store.begin_trial(b.id, i, f, 20.0, f / 2.7, None)
            store.finish_trial(
                tid,
                "completed",
                recording=recording(f, 20.0, 10 + i, None),
                scores={"twi": 0.3, "tip_deflection_rad": tip, "thrust_mean_n": 0.01},
                objective=tip,
            )
    return path


def test_list_json(db: Path, capsys: pytest.CaptureFixture[str]) -> None:
    doc = run_json(capsys, "results", "list", "--db", f"sqlite:///{db}")
    by_name = {c["name"]: c for c in doc["campaigns"]}
    assert set(by_name) == {"twin-run", "bench"}
    assert by_name["twin-run"]["trials"] == 8
    assert by_name["twin-run"]["trials_by_status"] == {"completed": 6, "failed": 1, "running": 1}
    assert by_name["bench"]["config_hash"] == "b" * 64


def test_show_json_has_the_documented_fields(db: Path, capsys: pytest.CaptureFixture[str]) -> None:
    doc = run_json(capsys, "results", "show", "twin-run", "--db", str(db))
    trials = doc["trials"]
    assert [t["index"] for t in trials] == list(range(8))
    required = {
        "index",
        "status",
        "frequency_hz",
        "amplitude_rad",
        "ratio",
        "twi",
        "tip_deflection_rad",
        "thrust_mean_n",
        "proposal_seconds",
        "duration_seconds",
        "truth",
    }
    for t in trials:
        assert required <= set(t)
    for t, (f, a, twi, tip, thrust) in zip(trials, TWIN_TRIALS, strict=False):
        assert (t["status"], t["frequency_hz"]) == ("completed", f)
        assert t["amplitude_rad"] == pytest.approx(a * math.pi / 180.0, rel=1e-12)  # SI
        assert t["ratio"] == pytest.approx(f / F0)
        assert (t["twi"], t["tip_deflection_rad"], t["thrust_mean_n"]) == (twi, tip, thrust)
        assert t["truth"] == {
            "twi": pytest.approx(twi + 0.01),
            "tip_deflection_rad": pytest.approx(tip + 0.02),
            "thrust_mean_n": thrust,
        }
        # Device duration: the recording's last sample time, (n - 1) / 200 Hz.
        n = int(3 / f * 200)
        assert t["duration_seconds"] == pytest.approx((n - 1) / 200.0)
    assert trials[3]["proposal_seconds"] == pytest.approx(1.5)
    assert trials[6]["status"] == "failed" and trials[6]["twi"] is None
    assert trials[6]["reason"] == "stall: no frame for 0.5 s"
    assert trials[7]["status"] == "running"
    assert doc["units"]["tip_deflection_rad"] == "rad"
    assert doc["units"]["amplitude_rad"] == "rad" and doc["units"]["thrust_mean_n"] == "N"
    assert doc["campaign"]["objective"] == {"metric": "twi", "direction": "maximize"}
    hw = run_json(capsys, "results", "show", "bench", "--db", str(db))
    assert all(t["truth"] is None for t in hw["trials"])  # null on hardware


def test_show_table_goes_to_stdout_without_json(
    db: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, _ = run(capsys, "results", "show", "twin-run", "--db", str(db))
    assert code == 0
    assert "twin-run" in out and "true TWI" in out


def test_trial_json_lists_arrays(db: Path, capsys: pytest.CaptureFixture[str]) -> None:
    doc = run_json(capsys, "results", "trial", "twin-run", "2", "--db", str(db))
    trial = doc["trial"]
    assert trial["index"] == 2 and trial["frequency_hz"] == 2.56
    n = int(3 / 2.56 * 200)
    assert trial["arrays"]["recording.pressure_kpa"] == {"dtype": "float64", "shape": [n, 3]}
    assert trial["arrays"]["recording.pressure_counts"]["dtype"] == "int32"
    assert trial["arrays"]["shape.coords"]["shape"] == [len(range(0, n, 4)), 2]
    assert trial["recording"]["waveform"]["frequency_hz"] == 2.56
    assert trial["proposal"] == {"phase": "initial", "fit_seconds": 1.0}


def test_best_follows_the_campaign_direction(db: Path, capsys: pytest.CaptureFixture[str]) -> None:
    doc = run_json(capsys, "results", "best", "twin-run", "--db", str(db))
    assert doc["best"]["index"] == 3 and doc["best"]["twi"] == 0.66  # the largest TWI
    assert doc["completed_trials"] == 6
    doc = run_json(capsys, "results", "best", "bench", "--db", str(db))
    assert doc["objective"] == {"metric": "tip_deflection", "direction": "minimize"}
    assert doc["best"]["index"] == 1 and doc["best"]["tip_deflection_rad"] == 0.05  # the smallest


@pytest.mark.parametrize("fmt", ["csv", "json", "parquet"])
def test_export_reads_back_with_pandas(
    db: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], fmt: str
) -> None:
    out = tmp_path / f"trials.{fmt}"
    code, stdout, err = run(
        capsys, "results", "export", "twin-run", "--format", fmt, "--out", str(out), "--db", str(db)
    )
    assert code == 0, err
    assert stdout == ""
    readers = {
        "csv": pd.read_csv,
        "json": lambda p: pd.read_json(p, precise_float=True),
        "parquet": pd.read_parquet,
    }
    df = readers[fmt](out)
    assert len(df) == 8
    assert list(df["index"]) == list(range(8))
    done = df[df["status"] == "completed"]
    assert list(done["frequency_hz"]) == [t[0] for t in TWIN_TRIALS]
    assert list(done["twi"]) == [t[2] for t in TWIN_TRIALS]
    assert np.allclose(done["truth_twi"], [t[2] + 0.01 for t in TWIN_TRIALS])
    assert "frames_dropped" in df.columns


def export(capsys: pytest.CaptureFixture[str], db: Path, *args: str) -> tuple[int, str, str]:
    return run(capsys, "results", "export", "twin-run", "--db", str(db), *args)


def test_export_never_overwrites_unless_forced_and_then_replaces_whole(
    db: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    kept = tmp_path / "trials.csv"
    kept.write_text("precious\n")
    code, _, err = export(capsys, db, "--out", str(kept))
    assert code == 2 and "exists; add --force" in err and "Traceback" not in err
    assert kept.read_text() == "precious\n"
    inode = kept.stat().st_ino
    code, _, err = export(capsys, db, "--out", str(kept), "--force")
    assert code == 0, err
    assert len(pd.read_csv(kept)) == 8
    # Renamed into place, not rewritten in place: a new inode, and no temporary file left.
    assert kept.stat().st_ino != inode
    assert sorted(p.name for p in tmp_path.iterdir()) == ["trials.csv"]


def test_export_format_follows_the_suffix_or_is_refused(
    db: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, _, err = export(capsys, db, "--out", str(tmp_path / "t.parquet"))
    assert code == 0, err
    assert (tmp_path / "t.parquet").read_bytes()[:4] == b"PAR1"  # Parquet's magic number
    assert len(pd.read_parquet(tmp_path / "t.parquet")) == 8
    for args, words in (
        (("--out", str(tmp_path / "u.parquet"), "--format", "csv"), "suffix says parquet"),
        (("--out", str(tmp_path / "u.txt")), "'.txt' is not an export format"),
        (("--out", str(tmp_path / "u")), "no suffix"),
    ):
        code, _, err = export(capsys, db, *args)
        assert code == 2 and words in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.parquet"]
    code, _, err = export(capsys, db, "--out", str(tmp_path / "u"), "--format", "json")
    assert code == 0 and len(json.loads((tmp_path / "u").read_text())) == 8


def test_export_dash_is_stdout(
    db: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import io

    monkeypatch.chdir(tmp_path)
    code, out, err = export(capsys, db, "--out", "-")
    assert code == 0, err
    assert list(pd.read_csv(io.StringIO(out))["index"]) == list(range(8))
    assert list(tmp_path.iterdir()) == []  # no file called "-"


def test_export_refuses_bad_targets_and_the_database_itself(
    db: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import hashlib

    before = hashlib.sha256(db.read_bytes()).hexdigest()
    for args, words in (
        (("--out", str(tmp_path)), "is a folder"),
        (("--out", "/dev/full", "--force"), "not a regular file"),
        (("--out", ""), "empty file name"),
        (("--out", str(db), "--format", "csv", "--force"), "results database"),
    ):
        code, _, err = export(capsys, db, *args)
        assert code == 2 and words in err and "Traceback" not in err, err
    # The default database, ./results.db, named as the output: refused too.
    monkeypatch.chdir(db.parent)
    code, _, err = run(
        capsys, "results", "export", "twin-run", "--out", "results.db", "--format", "csv"
    )
    assert code == 2 and "results database" in err
    assert hashlib.sha256(db.read_bytes()).hexdigest() == before
    assert list(tmp_path.iterdir()) == []


def test_export_to_a_full_stdout_exits_2_without_a_traceback(db: Path) -> None:
    argv = ["results", "export", "twin-run", "--out", "-", "--db", str(db)]
    with open("/dev/full", "wb") as full:  # every write fails with ENOSPC
        proc = run_tentacle(*argv, cwd=ROOT, timeout=120, stdout=full)
    assert proc.returncode == 2, proc.stderr
    assert "No space left on device" in proc.stderr
    assert "Traceback" not in proc.stderr and "Exception ignored" not in proc.stderr


def test_api_dataframe(db: Path) -> None:
    from orchestrator import api

    df = api.trials_dataframe("twin-run", db=f"sqlite:///{db}")
    assert df.shape[0] == 8
    assert str(df["started_at"].dt.tz) == "UTC"
    arrays = api.trial_arrays("twin-run", 0, db=str(db))
    assert arrays["recording.pressure_kpa"].shape[1] == 3
    rec = api.load_recording("twin-run", 0, db=str(db))
    assert rec.waveform.frequency_hz == 0.64
    campaigns = api.campaigns_dataframe(str(db))
    assert set(campaigns["name"]) == {"twin-run", "bench"}


def test_the_api_docstring_names_the_frames_real_columns(db: Path) -> None:
    """The units paragraph of orchestrator/api.py names columns a real frame has (issue 25:
    it promised the amplitude in degrees; the frame holds ``amplitude_rad`` only)."""
    from orchestrator import api

    doc = api.__doc__ or ""
    paragraph = doc[doc.index("Values are") :]
    named = set(re.findall(r"``(\w+)``", paragraph)) - {"trials_dataframe"}
    assert {"frequency_hz", "amplitude_rad", "offset_rad", "started_at"} <= named
    df = api.trials_dataframe("twin-run", db=str(db))
    assert named <= set(df.columns), named - set(df.columns)
    # The stored setting was 10, 20, 30 deg: the column holds it in radians.
    completed = df[df["status"] == "completed"].sort_values("index")
    assert completed["amplitude_rad"].tolist() == pytest.approx(
        [math.radians(a) for _, a, *_ in TWIN_TRIALS]
    )
    assert completed["frequency_hz"].tolist() == pytest.approx([f for f, *_ in TWIN_TRIALS])


def test_bad_database_and_names_exit_2(
    db: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    missing = tmp_path / "nothing-here.db"
    code, out, err = run(capsys, "results", "list", "--db", str(missing))
    assert code == 2 and out == ""
    assert "no database at" in err and "Traceback" not in err
    assert not missing.exists()  # a query never creates a database
    code, _, err = run(capsys, "results", "show", "twin-rn", "--db", str(db))
    assert code == 2 and "no campaign named 'twin-rn'" in err and "did you mean 'twin-run'" in err
    code, _, err = run(capsys, "results", "trial", "twin-run", "99", "--db", str(db))
    assert code == 2 and "has no trial 99" in err
    code, _, err = run(capsys, "results", "list", "--db", str(tmp_path / "no" / "dir" / "x.db"))
    assert code == 2
    code, _, err = run(
        capsys, "results", "export", "twin-run", "--format", "xlsx", "--out", "x", "--db", str(db)
    )
    assert code == 2 and "--format" in err
    # No SQLAlchemy dialect is called this: a clear exit 2, and the password stays hidden.
    code, out, err = run(capsys, "results", "list", "--db", "nosuchdialect://me:s3cret@host/db")
    assert code == 2 and out == "" and "Traceback" not in err
    assert "cannot use this URL" in " ".join(err.split()) and "s3cret" not in err


def test_newer_database_is_refused_with_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "future.db"
    Store.open(f"sqlite:///{path}").close()
    with sqlite3.connect(path) as con:
        con.execute("UPDATE alembic_version SET version_num = '0042_future'")
    code, out, err = run(capsys, "results", "list", "--db", str(path), "--json")
    assert code == 2 and out == ""
    assert "newer than this software" in " ".join(err.split())


def test_fig5_series_groups_by_amplitude_sorted_by_ratio(db: Path) -> None:
    with Store.open(f"sqlite:///{db}", create=False) as store:
        trials = store.trials(store.get_campaign("twin-run").id)
    series = {s["amplitude_deg"]: s for s in fig5_series(trials, F0)}
    assert sorted(series) == [10.0, 20.0, 30.0]
    s20 = series[20.0]
    assert s20["ratio"] == pytest.approx([1.28 / F0, 1.90 / F0, 3.20 / F0])
    assert s20["thrust_n"] == pytest.approx([0.025, 0.031, 0.048])
    assert s20["thrust_smooth_n"] == pytest.approx([0.028, (0.025 + 0.031 + 0.048) / 3, 0.0395])
    assert s20["tip_deflection_deg"] == pytest.approx([math.degrees(x) for x in (0.21, 0.26, 0.30)])


@pytest.mark.slow
def test_plot_writes_the_figures(
    db: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "figs"
    code, _, err = run(capsys, "results", "plot", "twin-run", "--out", str(out), "--db", str(db))
    assert code == 0, err
    names = sorted(p.name for p in out.iterdir())
    # trial 3: the best TWI; fig5d: the modes of the lowest (4) and highest (3) TWI trials
    assert names == ["fig5.png", "fig5d.png", "posterior.png", "trial-3.png"]
    for p in out.iterdir():
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_results_commands_do_not_import_torch(db: Path) -> None:
    code = (
        "import sys\n"
        "import orchestrator.commands.results\n"
        "from orchestrator.cli import main\n"
        "try:\n"
        f"    main(['results', 'list', '--json', '--db', {str(db)!r}])\n"
        "except SystemExit as exc:\n"
        "    assert not exc.code, exc.code\n"
        "heavy = sorted(m for m in ('torch', 'botorch', 'gpytorch', 'matplotlib', 'pandas')"
        " if m in sys.modules)\n"
        "print('HEAVY', heavy, file=sys.stderr)\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0, proc.stderr
    assert "HEAVY []" in proc.stderr
    assert json.loads(proc.stdout)["campaigns"]


def test_quick_listing_agrees_with_the_store(db: Path) -> None:
    from orchestrator.store.quick import list_campaigns
    from orchestrator.store.views import campaign_json

    with Store.open(f"sqlite:///{db}", create=False) as store:
        via_orm = [campaign_json(s["campaign"], s["counts"]) for s in store.campaign_summaries()]
    assert list_campaigns(db) == via_orm
