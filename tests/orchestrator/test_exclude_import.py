"""Excluding a trial, notes, the audit log and importing earlier trials, end to end on the
simulated rig.

Independent truths: the next proposal after ``results exclude`` is compared with the
project's proposer fitted in the test on the observation list the test builds itself from
the stored rows, without the excluded point (same seed, same warm start); an import is
compared with the CSV file ``results export`` wrote (read back with Python's ``csv``); the
audit log's "who" with the OS (``getpass``, ``socket``); refusals with the file the test
wrote, and nothing written is read back with ``sqlite3``.
"""

from __future__ import annotations

import csv
import getpass
import json
import math
import socket
import sqlite3
from pathlib import Path
from typing import Any

import pytest

from tests.testing.campaign import rows, write_campaign
from tests.testing.cli import run


def _proposer(path: Path) -> Any:
    from orchestrator.campaign.setup import build_proposer
    from orchestrator.config import load_campaign

    return build_proposer(load_campaign(path))


def _observations(rs: list[dict[str, Any]], skip: set[int] = frozenset()) -> list[Any]:  # type: ignore[assignment]
    """Completed rows as the optimiser's observations, in index order (the test's own)."""
    from orchestrator.optimiser import Observation

    return [
        Observation(
            float(r["frequency_hz"]),
            float(r["amplitude_deg"]),
            float(r["twi"]),
            "completed",
            r["duration_seconds"] or None,
        )
        for r in rs
        if r["status"] == "completed" and r["idx"] not in skip
    ]


def _warm(rs: list[dict[str, Any]]) -> Any:
    """The last stored hyperparameters (the proposer's warm start)."""
    warm = None
    for r in rs:
        hp = json.loads(r["proposal_json"] or "{}").get("hyperparameters")
        if hp is not None:
            warm = hp
    return warm


def _setting(r: dict[str, Any]) -> tuple[float, float]:
    s = json.loads(r["proposal_json"])["setting"]
    return s["frequency_hz"], s["amplitude_deg"]


def _audit(db: Path) -> list[tuple[Any, ...]]:
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        return con.execute(
            'SELECT "user", host, action, trial_index, detail FROM audit_log ORDER BY id'
        ).fetchall()
    finally:
        con.close()


@pytest.mark.slow
def test_an_excluded_trial_changes_the_next_proposal_exactly_as_refitting_without_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = write_campaign(tmp_path, trials=4, cycles=3)
    db = tmp_path / "r.db"
    assert run(capsys, "run", str(path))[0] == 0
    before = rows(db)
    best = max((r for r in before if r["status"] == "completed"), key=lambda r: r["twi"])
    k = int(best["idx"])
    code, _, err = run(
        capsys, "results", "exclude", "e2e", str(k), "--reason", "air bubble", "--db", str(db)
    )
    assert code == 0, err
    code, out, _ = run(capsys, "results", "best", "e2e", "--db", str(db), "--json")
    assert json.loads(out)["best"]["index"] != k  # best stops using it at once
    write_campaign(tmp_path, trials=5, cycles=3)
    code, _, err = run(capsys, "run", str(path), "--resume", "--extend")
    assert code == 0, err
    after = rows(db)
    assert [r["id"] for r in after[:4]] == [r["id"] for r in before]  # kept, not re-run
    assert len(after) == 5
    proposer = _proposer(path)
    want = proposer.propose(_observations(before, {k}), _warm(before)).setting
    assert _setting(after[4]) == (want.frequency_hz, want.amplitude_deg)
    with_it = proposer.propose(_observations(before), _warm(before)).setting
    assert (with_it.frequency_hz, with_it.amplitude_deg) != _setting(after[4])
    code, out, _ = run(capsys, "results", "show", "e2e", "--db", str(db), "--json")
    shown = {t["index"]: t for t in json.loads(out)["trials"]}
    assert shown[k]["excluded"] == "air bubble" and shown[k]["twi"] == best["twi"]
    log = _audit(db)
    assert log == [(getpass.getuser(), socket.gethostname(), "exclude", k, "air bubble")]
    code, out, _ = run(capsys, "results", "audit", "e2e", "--db", str(db), "--json")
    (entry,) = json.loads(out)["audit"]
    assert entry["action"] == "exclude" and entry["trial_index"] == k and entry["at"]


@pytest.mark.slow
def test_an_export_of_another_campaign_imports_round_trip_and_the_model_sees_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    db = tmp_path / "r.db"
    other = write_campaign(tmp_path, trials=3, cycles=3, file="other.yaml", name="other")
    other_text = other.read_text().replace("seed=3", "seed=8")
    other.write_text(other_text)
    assert run(capsys, "run", str(other))[0] == 0
    csv_path = tmp_path / "other.csv"
    code, _, err = run(
        capsys, "results", "export", "other", "--out", str(csv_path), "--db", str(db)
    )
    assert code == 0, err
    path = write_campaign(tmp_path, trials=2, cycles=3)
    assert run(capsys, "run", str(path))[0] == 0
    code, _, err = run(capsys, "results", "import", "e2e", str(csv_path), "--db", str(db))
    assert code == 0, err
    with csv_path.open(newline="") as f:
        source = [r for r in csv.DictReader(f) if r["status"] == "completed"]
    out_path = tmp_path / "e2e.csv"
    run(capsys, "results", "export", "e2e", "--out", str(out_path), "--db", str(db))
    with out_path.open(newline="") as f:
        imported = [r for r in csv.DictReader(f) if r["proposal_phase"] == "imported"]
    assert len(imported) == len(source) == 3
    for got, src in zip(imported, source, strict=True):
        for column in (
            "frequency_hz",
            "amplitude_rad",
            "twi",
            "tip_deflection_rad",
            "thrust_mean_n",
            "thrust_std_n",
            "truth_twi",
            "duration_seconds",
        ):
            assert math.isclose(float(got[column]), float(src[column]), rel_tol=1e-12), column
    e2e_rows = rows(db, "campaign_id = (SELECT id FROM campaigns WHERE name = 'e2e')")
    provenance = json.loads(e2e_rows[2]["proposal_json"])["imported"]
    assert provenance["file"] == str(csv_path.resolve()) and provenance["row"] == 1
    import hashlib

    assert provenance["sha256"] == hashlib.sha256(csv_path.read_bytes()).hexdigest()
    # The next run counts no import toward its budget and proposes from them too.
    write_campaign(tmp_path, trials=3, cycles=3)
    code, _, err = run(capsys, "run", str(path), "--resume", "--extend")
    assert code == 0, err
    after = rows(db, "campaign_id = (SELECT id FROM campaigns WHERE name = 'e2e')")
    assert len(after) == 6 and after[5]["proposal_phase"] == "model"
    want = _proposer(path).propose(_observations(after[:5]), _warm(after[:5])).setting
    assert _setting(after[5]) == (want.frequency_hz, want.amplitude_deg)
    actions = [a[2] for a in _audit(db)]
    assert actions == ["import"]


def _export_like(path: Path, rows_: list[dict[str, Any]]) -> Path:
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows_[0]))
        w.writeheader()
        w.writerows(rows_)
    return path


GOOD = {"status": "completed", "frequency_hz": 1.5, "amplitude_rad": math.radians(20), "twi": 0.5}


@pytest.mark.parametrize(
    ("bad", "said"),
    [
        (
            {"amplitude_deg": 20.0, "amplitude_rad": None},
            "'amplitude_rad' is missing; the file has amplitude_deg",
        ),
        ({"frequency_hz": 40.0}, "row 2, column 'frequency_hz': 40 Hz is outside"),
        (
            {"amplitude_rad": math.radians(15)},
            "row 2, column 'amplitude_rad': 15 deg is not one of",
        ),
        ({"twi": "inf"}, "row 2, column 'twi': not a finite number"),
    ],
    ids=["units", "bounds", "listed-values", "score"],
)
def test_an_import_that_does_not_fit_is_refused_by_row_and_column_and_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], bad: dict[str, Any], said: str
) -> None:
    path = write_campaign(tmp_path, trials=1, cycles=2)
    db = tmp_path / "r.db"
    assert run(capsys, "run", str(path))[0] == 0
    second = {**GOOD, **bad}
    first = {k: GOOD.get(k, second[k]) for k in second}
    if "amplitude_deg" in bad:
        first = second = {k: v for k, v in second.items() if v is not None}
    f = _export_like(tmp_path / "bad.csv", [first, second])
    code, _, err = run(capsys, "results", "import", "e2e", str(f), "--db", str(db))
    assert code == 2 and said in " ".join(err.split()) and "Traceback" not in err, err
    assert len(rows(db)) == 1 and _audit(db) == []


def test_a_setting_over_the_speed_limit_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = write_campaign(
        tmp_path,
        trials=1,
        cycles=2,
        rig={"limits": {"max_speed_deg_s": 200}},
        search_space={"frequency": {"min": 0.1, "max": 0.8, "unit": "ratio"}},
    )
    db = tmp_path / "r.db"
    assert run(capsys, "run", str(path))[0] == 0
    fast = {**GOOD, "frequency_hz": 2.0, "amplitude_rad": math.radians(30)}
    f = _export_like(tmp_path / "fast.csv", [fast])
    code, _, err = run(capsys, "results", "import", "e2e", str(f), "--db", str(db))
    assert code == 2 and "over the rig's speed limit of 200 deg/s" in " ".join(err.split()), err
    assert len(rows(db)) == 1 and _audit(db) == []


def _stored_trials(folder: Path) -> tuple[Path, list[float]]:
    """A campaign of five completed trials written through the Store (TWI values chosen
    here, the best at index 2), no run needed."""
    from orchestrator import __version__
    from orchestrator.config import config_hash, load_campaign
    from orchestrator.store import Store

    path = write_campaign(folder, name="lab", trials=5)
    db = folder / "r.db"
    twi = [0.31, 0.42, 0.77, 0.55, 0.12]
    with Store.open(f"sqlite:///{db}") as store:
        c = store.create_campaign(
            "lab", path.read_text(), config_hash(load_campaign(path)), __version__
        )
        for i, value in enumerate(twi):
            tid = store.begin_trial(c.id, i, 1.0 + 0.2 * i, 20.0, (1.0 + 0.2 * i) / 3.2, {})
            scores = {"twi": value, "tip_deflection_rad": 0.1, "thrust_mean_n": 0.01}
            store.finish_trial(tid, "completed", scores=scores, objective=value)
    return db, twi


def test_include_undoes_an_exclusion_and_notes_and_refusals_are_logged_or_write_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    db, twi = _stored_trials(tmp_path)
    top = twi.index(max(twi))

    def best() -> int:
        code, out, err = run(capsys, "results", "best", "lab", "--db", str(db), "--json")
        assert code == 0, err
        return int(json.loads(out)["best"]["index"])

    def said(*argv: str) -> tuple[int, str]:
        code, _out, err = run(capsys, *argv, "--db", str(db))
        return code, err

    assert said("results", "exclude", "lab", str(top), "--reason", "a bubble")[0] == 0
    assert best() == twi.index(sorted(twi)[-2])  # the next best stored value
    assert said("results", "include", "lab", str(top), "--reason", "it was fine")[0] == 0
    assert best() == top
    assert said("results", "note", "lab", "3", "checked by hand")[0] == 0
    code, out, _ = run(capsys, "results", "show", "lab", "--db", str(db), "--json")
    shown = {t["index"]: t for t in json.loads(out)["trials"]}
    assert shown[top]["excluded"] is None and "checked by hand" in json.dumps(shown[3]["notes"])
    me = (getpass.getuser(), socket.gethostname())
    logged = [
        (*me, "exclude", top, "a bubble"),
        (*me, "include", top, "it was fine"),
        (*me, "note", 3, "checked by hand"),
    ]
    assert _audit(db) == logged
    # What does not apply is refused (exit 2, named) and leaves the log as it was.
    for argv, words in [
        (("results", "include", "lab", "1"), "trial 1 is not excluded"),
        (("results", "exclude", "lab", "9", "--reason", "x"), "the campaign has no trial 9"),
        (("results", "note", "lab", "1", " "), "the note is empty"),
    ]:
        code, err = said(*argv)
        assert code == 2 and words in err and "Traceback" not in err, (argv, err)
    assert said("results", "exclude", "lab", "1", "--reason", "once")[0] == 0
    code, err = said("results", "exclude", "lab", "1", "--reason", "twice")
    assert code == 2 and "Traceback" not in err
    assert _audit(db) == [*logged, (*me, "exclude", 1, "once")]
