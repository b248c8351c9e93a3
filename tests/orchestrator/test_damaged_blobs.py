"""A trial whose stored array is damaged is named, and the rest of the campaign still works.

Issue 25: garbage in one blob (the database pages themselves fine) gave a traceback from
``results trial``, ``plot`` and ``rescore`` and a 500 from the dashboard. A real campaign is
run on the simulated rig, one trial's ``recording.t_s`` bytes are overwritten with garbage
by a plain sqlite3 UPDATE (as a damaged disk or a careless hand would), and each command is
run as a user runs it; the dashboard is the real ``tentacle serve``.
"""

from __future__ import annotations

import json
import shutil
import sqlite3
from pathlib import Path

import pytest

from tests.testing.cli import run_tentacle
from tests.testing.dashboard import serving, write_campaign

NAME = "damaged"


@pytest.fixture(scope="module")
def pristine(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("damage")
    done = run_tentacle("run", str(write_campaign(folder, NAME, trials=3)), cwd=folder)
    assert done.returncode == 0, done.stderr[-3000:]
    return folder / "r.db"


@pytest.fixture
def damaged(pristine: Path, tmp_path: Path) -> tuple[Path, int]:
    """A copy of the campaign with the best trial's time axis overwritten by garbage; the
    database and the index of the damaged trial."""
    db = tmp_path / "r.db"
    shutil.copyfile(pristine, db)
    with sqlite3.connect(db) as conn:
        (index, trial_id) = conn.execute(
            "SELECT \"index\", id FROM trials WHERE status = 'completed' ORDER BY twi DESC LIMIT 1"
        ).fetchone()
        (size,) = conn.execute(
            "SELECT length(data) FROM blobs WHERE trial_id = ? AND name = 'recording.t_s'",
            (trial_id,),
        ).fetchone()
        garbage = bytes((7 * k + 3) % 256 for k in range(size))  # same length, not .npy
        conn.execute(
            "UPDATE blobs SET data = ? WHERE trial_id = ? AND name = 'recording.t_s'",
            (garbage, trial_id),
        )
    return db, index


def _completed(db: Path) -> list[int]:
    with sqlite3.connect(db) as conn:
        rows = conn.execute("SELECT \"index\" FROM trials WHERE status = 'completed'")
        return sorted(i for (i,) in rows)


def _tentacle(db: Path, *args: str) -> tuple[int, str, str]:
    done = run_tentacle(*args, "--db", str(db), cwd=db.parent)
    return done.returncode, done.stdout, " ".join(done.stderr.split())


def _names_the_damage(text: str, index: int) -> None:
    assert f"campaign {NAME!r}, trial {index} " in text, text
    assert "'recording.t_s' is damaged" in text, text
    assert "Traceback" not in text


def test_results_trial_reports_the_damaged_trial_in_one_line(damaged: tuple[Path, int]) -> None:
    db, index = damaged
    rc, out, err = _tentacle(db, "results", "trial", NAME, str(index))
    assert rc == 1, err
    assert err.count("error:") == 1 and err.startswith("error:"), err
    _names_the_damage(err, index)
    other = next(i for i in _completed(db) if i != index)
    rc, out, err = _tentacle(db, "results", "trial", NAME, str(other), "--json")
    assert rc == 0, err
    assert "recording.t_s" in json.loads(out)["trial"]["arrays"]


def test_plot_leaves_the_damaged_trial_out_and_draws_the_rest(
    damaged: tuple[Path, int],
) -> None:
    db, index = damaged
    figs = db.parent / "figs"
    rc, _out, err = _tentacle(db, "results", "plot", NAME, "--out", str(figs))
    assert rc == 0, err
    assert "warning:" in err
    _names_the_damage(err, index)
    drawn = sorted(p.name for p in figs.iterdir())
    assert "fig5.png" in drawn and "posterior.png" in drawn, drawn
    assert f"trial-{index}.png" not in drawn, drawn


def test_rescore_skips_the_damaged_trial_and_rescores_the_rest(
    damaged: tuple[Path, int],
) -> None:
    db, index = damaged
    rc, out, err = _tentacle(db, "results", "rescore", NAME, "--json")
    assert rc == 0, err
    _names_the_damage(err, index)
    summary = json.loads(out)
    others = [i for i in _completed(db) if i != index]
    assert sorted(r["index"] for r in summary["trials"]) == others
    assert [d["index"] for d in summary["damaged"]] == [index]
    with sqlite3.connect(db) as conn:  # the others' new scores are in the database
        (written,) = conn.execute("SELECT count(*) FROM rescores").fetchone()
    assert written == len(others)


def test_the_dashboard_shows_the_damaged_trial_instead_of_a_500(
    damaged: tuple[Path, int],
) -> None:
    db, index = damaged
    with serving(db) as served:
        status, _headers, body = served.get(f"/campaigns/{NAME}/trials/{index}")
        assert status == 200, body[:500]
        page = " ".join(body.decode().split())
        assert "damaged:" in page and f"trial {index} " in page, page[-2000:]
        for path in ("", "/traces"):
            doc = served.json(f"/api/campaigns/{NAME}/trials/{index}{path}")
            damage = doc["trial"]["damaged"] if path == "" else doc["damaged"]
            _names_the_damage(damage, index)
        status, _headers, _body = served.get(f"/campaigns/{NAME}")
        assert status == 200
