"""The store against a hostile tester: damaged and read-only files, foreign files, a swapped
estimator, a resume from another folder, NaN weights, a full disk.

Independent truths: files are damaged, truncated and write-protected by hand; what is in
them is read with Python's own ``sqlite3`` and their bytes hashed; a read-only file is made
read-only by the operating system (a process without write permission), a full disk by the
kernel's file-size limit (``RLIMIT_FSIZE``), NaN weights by writing NaN into a real
checkpoint and freezing it again with a valid hash.
"""

from __future__ import annotations

import hashlib
import os
import resource
import shutil
import sqlite3
import subprocess
from pathlib import Path

import numpy as np
import pytest

from estimators.checkpoint import load_checkpoint, save_checkpoint
from estimators.estimator import FROZEN_DIR
from orchestrator.store import Store
from tests.testing.campaign import campaign_yaml
from tests.testing.cli import run, run_tentacle
from tests.testing.figure_data import TWIN_TRIALS, TWIN_YAML, AffineShape, recording

DRAGONSKIN = FROZEN_DIR / "dragonskin-affine.safetensors"
# Another estimator of the same tentacle: one of another material is refused before its hash
# is compared (tests/orchestrator/test_estimator_choice.py).
OTHER = FROZEN_DIR / "dragonskin-polynomial.safetensors"


def campaign_text(name: str, checkpoint: str, db: str, trials: int = 1) -> str:
    return campaign_yaml(
        name=name,
        search_space={"amplitude_deg": {"values": [20]}},
        objective=None,
        optimiser={"initial_design": 2, "exploration_ratio": None},
        estimator={"checkpoint": checkpoint},
        budget={"max_trials": trials},
        failure_budget=None,
        database=db,
    )


def flat(text: str) -> str:
    """The text without line breaks or spaces (rich may wrap a message anywhere)."""
    return "".join(text.split())


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def content_hash(path: Path) -> str:
    return load_checkpoint(path).content_hash


def twin_db(path: Path) -> Path:
    """A results database with one campaign of completed trials, written through the Store."""
    with Store.open(f"sqlite:///{path}") as store:
        c = store.create_campaign("twin-run", TWIN_YAML, "a" * 64, "0.1.0")
        for i, (f, a, twi, tip, thrust) in enumerate(TWIN_TRIALS):
            tid = store.begin_trial(c.id, i, f, a, f / 3.2, {"phase": "initial"})
            rec = recording(f, a, i, None)
            scores = {"twi": twi, "tip_deflection_rad": tip, "thrust_mean_n": thrust}
            store.finish_trial(
                tid,
                "completed",
                recording=rec,
                shape=AffineShape(rec),
                scores=scores,
                objective=twi,
            )
    assert not Path(f"{path}-wal").exists()  # closed: everything is in the main file
    return path


# ---------------------------------------------------------------------------- damaged files


DAMAGED = (
    "trials",
    "sqlite_autoindex_trials_1",
    "ix_trials_campaign_id",
    "ix_trials_status",
    "blobs",
)


def damage(path: Path) -> None:
    """Overwrite every page of the trials and blobs tables and their indexes with garbage
    (the schema and the campaigns table stay whole, so the file still opens)."""
    page = 4096
    con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    marks = ", ".join("?" * len(DAMAGED))
    query = f"SELECT pageno FROM dbstat WHERE name IN ({marks})"
    pages = [n for (n,) in con.execute(query, DAMAGED)]
    con.close()
    data = bytearray(path.read_bytes())
    for n in pages:  # 0xFF: no valid b-tree page type, so every one is reported damaged
        data[(n - 1) * page : n * page] = b"\xff" * page
    path.write_bytes(bytes(data))


@pytest.mark.parametrize(
    "command",
    [
        ["results", "list"],
        ["results", "show", "twin-run"],
        ["results", "trial", "twin-run", "1"],
        ["results", "export", "twin-run", "--out", "OUT"],
        ["resume", "twin-run"],
    ],
)
def test_a_damaged_database_is_exit_2_with_its_integrity_check(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], command: list[str]
) -> None:
    db = twin_db(tmp_path / "results.db")
    size = db.stat().st_size
    damage(db)
    assert db.stat().st_size == size
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    report = con.execute("PRAGMA integrity_check(5)").fetchone()[0]
    con.close()
    assert report != "ok"
    first_line = " ".join(report.splitlines()[:2])  # "*** in database main *** Page 12: ..."
    argv = [str(tmp_path / "out.csv") if a == "OUT" else a for a in command]
    code, _out, err = run(capsys, *argv, "--db", str(db))
    assert code == 2, err
    assert "Traceback" not in err
    assert flat(str(db)) in flat(err)
    assert "integrity_check" in err and flat(first_line) in flat(err)


def write_protect(path: Path) -> None:
    """Make ``path`` read-only to this process: chmod for a user, the immutable attribute
    for root (whom permissions do not stop)."""
    path.chmod(0o444)
    if os.geteuid() != 0:
        return
    if shutil.which("chattr") is None:
        if os.environ.get("CI"):
            pytest.fail("chattr (e2fsprogs, system-packages.txt) is needed to test as root")
        pytest.skip("chattr not installed: root cannot be refused a write otherwise")
    done = subprocess.run(["chattr", "+i", str(path)], capture_output=True, text=True)
    if done.returncode != 0:
        if os.environ.get("CI"):
            pytest.fail(f"chattr +i failed: {done.stderr}")
        pytest.skip(f"this file system has no immutable attribute: {done.stderr}")


def unprotect(path: Path) -> None:
    if os.geteuid() == 0 and shutil.which("chattr"):
        subprocess.run(["chattr", "-i", str(path)], capture_output=True)
    path.chmod(0o644)


def test_a_read_only_database_is_exit_2_naming_the_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    db = twin_db(tmp_path / "results.db")
    campaign = tmp_path / "new.yaml"
    campaign.write_text(campaign_text("new", "dragonskin-affine", f"sqlite:///{db}"))
    write_protect(db)
    try:
        before = sha(db)
        for argv in (["resume", "twin-run", "--db", str(db)], ["run", str(campaign)]):
            code, _out, err = run(capsys, *argv)
            assert code == 2, err
            assert "Traceback" not in err
            assert "read-only" in err and flat(str(db)) in flat(err)
        assert sha(db) == before
    finally:
        unprotect(db)


# ---------------------------------------------------------------------------- foreign files


def test_read_only_commands_never_change_a_foreign_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    foreign = tmp_path / "other.db"
    con = sqlite3.connect(foreign)
    con.execute("CREATE TABLE notes (body TEXT)")
    con.execute("INSERT INTO notes VALUES ('not ours')")
    con.commit()
    con.close()
    empty = tmp_path / "empty.db"
    empty.touch()
    before = sha(foreign)
    for db in (foreign, empty):
        for argv in (["results", "list"], ["results", "show", "x"]):
            code, _out, err = run(capsys, *argv, "--db", str(db))
            assert code == 2 and "Traceback" not in err
    assert sha(foreign) == before
    con = sqlite3.connect(f"file:{foreign}?mode=ro", uri=True)
    assert con.execute("PRAGMA journal_mode").fetchone()[0] == "delete"
    con.close()
    assert empty.stat().st_size == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty.db", "other.db"]


def test_read_only_commands_read_an_older_schema_without_upgrading_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from alembic import command

    from orchestrator.store.schema import _alembic_config

    db = twin_db(tmp_path / "results.db")
    with Store.open(f"sqlite:///{db}") as store, store._engines[0].begin() as conn:
        command.downgrade(_alembic_config(conn), "0001_initial")  # type: ignore[arg-type]
    before = sha(db)
    code, out, err = run(capsys, "results", "show", "twin-run", "--db", str(db), "--json")
    assert code == 0, err
    assert '"twin-run"' in out
    assert sha(db) == before
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    assert con.execute("SELECT version_num FROM alembic_version").fetchall() == [("0001_initial",)]
    con.close()


# ---------------------------------------------------------------------------- the estimator


def nan_checkpoint(path: Path) -> Path:
    """The shipped estimator with one weight matrix set to NaN, frozen again (valid hash)."""
    ckpt = load_checkpoint(DRAGONSKIN)
    tensors = {k: v.copy() for k, v in ckpt.tensors.items()}
    tensors[sorted(tensors)[0]][:] = np.nan
    meta = {k: v for k, v in ckpt.metadata.items() if k not in ("format", "version")}
    save_checkpoint(path, tensors, meta)
    load_checkpoint(path)  # the hash is valid: the file is as frozen
    return path


def test_rescore_with_nan_weights_is_exit_2_and_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    db = twin_db(tmp_path / "results.db")
    nan = nan_checkpoint(tmp_path / "nan.safetensors")
    argv = ["results", "rescore", "twin-run", "--estimator", str(nan), "--db", str(db)]
    code, _out, err = run(capsys, *argv)
    assert code == 2, err
    assert "Traceback" not in err and "notfinite" in flat(err)
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    assert con.execute("SELECT count(*) FROM rescores").fetchone()[0] == 0
    con.close()


def _campaign_in(folder: Path, name: str, checkpoint: str, db: str, trials: int = 1) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.yaml"
    text = campaign_text(name, checkpoint, db, trials)
    path.write_text(text, encoding="utf-8")
    return path


def _loaded_hashes(log: Path) -> list[str]:
    """The estimator hash prefixes the runs logged, in order."""
    words = [
        line.split("estimator ")[1].split()[0]
        for line in log.read_text().splitlines()
        if ": estimator " in line and line.rstrip().endswith("loaded")
    ]
    return words


@pytest.mark.slow
def test_resume_scores_with_the_campaign_files_estimator(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    # The campaign's folder holds its estimator; the current folder another estimator, of
    # the same relative name.
    sub = tmp_path / "sub"
    sub.mkdir()
    shutil.copy(DRAGONSKIN, sub / "est.safetensors")
    shutil.copy(OTHER, tmp_path / "est.safetensors")
    db = tmp_path / "r.db"
    path = _campaign_in(sub, "rel", "est.safetensors", f"sqlite:///{db}")
    monkeypatch.chdir(tmp_path)
    code, _out, err = run(capsys, "run", str(path.relative_to(tmp_path)))
    assert code == 0, err
    code, _out, err = run(capsys, "resume", "rel", "--db", str(db))
    assert code == 0, err
    own = content_hash(DRAGONSKIN)
    assert _loaded_hashes(tmp_path / "r.log") == [own[:12], own[:12]]
    # A campaign stored before its folder was recorded resolves from the current folder (as
    # before), and then the hash check refuses the other estimator's weights.
    con = sqlite3.connect(db)
    con.execute("DELETE FROM campaign_provenance")
    con.commit()
    con.close()
    code, _out, err = run(capsys, "resume", "rel", "--db", str(db))
    assert code == 2 and own in flat(err) and content_hash(OTHER) in flat(err)


@pytest.mark.slow
def test_a_replaced_checkpoint_is_refused_unless_allowed_and_then_recorded(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    shutil.copy(DRAGONSKIN, tmp_path / "est.safetensors")
    db = tmp_path / "r.db"
    path = _campaign_in(tmp_path, "swap", "est.safetensors", f"sqlite:///{db}")
    code, _out, err = run(capsys, "run", str(path))
    assert code == 0, err
    shutil.copy(OTHER, tmp_path / "est.safetensors")  # replaced between run and resume
    old, new = content_hash(DRAGONSKIN), content_hash(OTHER)
    for argv in (["resume", "swap", "--db", str(db)], ["run", str(path), "--resume"]):
        code, _out, err = run(capsys, *argv)
        assert code == 2, err
        assert old in flat(err) and new in flat(err) and "Traceback" not in err
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    history = con.execute("SELECT reason FROM campaign_configs ORDER BY id").fetchall()
    con.close()
    assert history == [("created",)]
    code, _out, err = run(capsys, "resume", "swap", "--db", str(db), "--allow-estimator-change")
    assert code == 0, err
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    history = [r[0] for r in con.execute("SELECT reason FROM campaign_configs ORDER BY id")]
    recorded = con.execute("SELECT estimator_hash FROM campaign_provenance").fetchall()
    con.close()
    assert history[0] == "created" and old in history[1] and new in history[1]
    assert recorded == [(new,)]


def test_a_resume_never_creates_a_database(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    path = _campaign_in(tmp_path / "sub", "eco-rel", "dragonskin-affine", "sqlite:///rel.db")
    monkeypatch.chdir(tmp_path)
    code, _out, err = run(capsys, "run", "sub/eco-rel.yaml", "--resume")
    assert code == 2 and "Traceback" not in err
    assert "nodatabaseat" in flat(err)
    assert not (tmp_path / "rel.db").exists() and not (path.parent / "rel.db").exists()


# ---------------------------------------------------------------------------- a full disk


def test_a_full_disk_reports_the_real_cause(tmp_path: Path) -> None:
    path = _campaign_in(tmp_path, "full", "dragonskin-affine", f"sqlite:///{tmp_path}/r.db", 6)
    limit = 400_000  # bytes per file: the schema and a trial or two fit (6 take ~1 MB)

    def small_files() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    proc = run_tentacle("run", str(path), cwd=tmp_path, timeout=300, preexec_fn=small_files)
    err = proc.stderr
    assert proc.returncode == 2, err[-3000:]
    assert "Traceback" not in err
    assert "databaseordiskisfull" in flat(err) or "diskI/Oerror" in flat(err)
    assert "isstill'running'" not in flat(err)
