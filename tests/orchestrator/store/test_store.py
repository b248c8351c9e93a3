"""The results database: schema versions, WAL concurrency, atomic trials, pickle-free blobs.

One suite over both backends (as Optuna's storage tests run over every backend): tests that
take ``store`` or ``store_url`` run on an SQLite file and on a real PostgreSQL server
(tests/testing/postgres.py); the SQLite-only ones (WAL, file damage, kill -9 of a writer)
take ``sqlite_store`` or ``db``.

Independent truths: the database is inspected with the driver itself (Python's ``sqlite3``,
psycopg), not through the Store; failures are real ones raised by the database itself (a
trigger), and blob round trips are compared byte for byte with the arrays that went in.
"""

from __future__ import annotations

import contextlib
import io
import os
import pickle  # only to build a hostile blob: the store must refuse it
import signal
import sqlite3
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from drivers.recording import RecordingQuality
from orchestrator.store import (
    HEAD_REVISION,
    KNOWN_REVISIONS,
    Store,
    StoreError,
    decode_npy,
    encode_npy,
)
from orchestrator.store.schema import script_revisions
from tests.testing.recordings import Shape, make_recording


@pytest.fixture
def db(tmp_path: Path) -> Path:
    return tmp_path / "results.db"


@pytest.fixture
def sqlite_store(db: Path) -> Iterator[Store]:
    s = Store.open(f"sqlite:///{db}")
    yield s
    s.close()


@pytest.fixture
def store(store_url: str) -> Iterator[Store]:
    s = Store.open(store_url)
    yield s
    s.close()


def raw(db: Path) -> sqlite3.Connection:
    return sqlite3.connect(db, timeout=0.1)


def raw_transaction(db: Path, begin: str) -> sqlite3.Connection:
    """Another connection to ``db``, in a transaction it began with ``begin`` itself."""
    con = raw(db)
    con.isolation_level = None  # sqlite3 begins nothing of its own
    con.execute(begin)
    return con


class Raw:
    """SQL straight through the driver (sqlite3 or psycopg), bypassing the Store."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.sqlite = url.startswith("sqlite")

    def __call__(self, query: str, params: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
        if self.sqlite:
            path = self.url.removeprefix("sqlite:///")
            with contextlib.closing(sqlite3.connect(path)) as con, con:
                cur = con.execute(query, params)
                return [tuple(r) for r in cur.fetchall()] if cur.description else []
        import psycopg

        with psycopg.connect(self.url.replace("postgresql+psycopg", "postgresql")) as con:
            cur = con.execute(query.replace("?", "%s"), params)  # type: ignore[arg-type]
            return [tuple(r) for r in cur.fetchall()] if cur.description else []


@pytest.fixture
def sql(store_url: str) -> Raw:
    return Raw(store_url)


def test_new_database_is_at_head(store: Store, sql: Raw) -> None:
    assert sql("SELECT version_num FROM alembic_version") == [(HEAD_REVISION,)]
    assert sql("SELECT count(*) FROM campaigns") == [(0,)]
    assert store.revision == HEAD_REVISION


def test_new_database_is_at_head_in_wal_mode(sqlite_store: Store, db: Path) -> None:
    store = sqlite_store
    with raw(db) as con:
        assert con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        assert con.execute("SELECT version_num FROM alembic_version").fetchall() == [
            (HEAD_REVISION,)
        ]
        tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    assert {"campaigns", "trials", "blobs", "rescores", "campaign_configs"} <= tables
    assert store.journal_mode == "wal"


def test_known_revisions_match_the_alembic_scripts() -> None:
    assert list(KNOWN_REVISIONS) == script_revisions()


def test_models_and_migrations_agree(store: Store) -> None:
    from alembic.autogenerate import compare_metadata
    from alembic.migration import MigrationContext

    from orchestrator.store.models import Base

    with store._engines[1].connect() as conn:
        ctx = MigrationContext.configure(conn, opts={"compare_type": True})
        assert compare_metadata(ctx, Base.metadata) == []


def test_newer_schema_is_refused(store_url: str, sql: Raw) -> None:
    Store.open(store_url).close()
    sql("UPDATE alembic_version SET version_num = '0099_from_the_future'")
    with pytest.raises(StoreError, match="newer than this software"):
        Store.open(store_url)
    # refused, not "upgraded" or altered
    assert sql("SELECT version_num FROM alembic_version") == [("0099_from_the_future",)]


def test_bad_paths_and_foreign_files_are_refused(tmp_path: Path) -> None:
    with pytest.raises(StoreError, match="no database at"):
        Store.open(f"sqlite:///{tmp_path / 'missing.db'}", create=False)
    assert not (tmp_path / "missing.db").exists()
    with pytest.raises(StoreError, match="does not exist"):
        Store.open(f"sqlite:///{tmp_path / 'no' / 'such' / 'x.db'}")
    junk = tmp_path / "junk.db"
    junk.write_bytes(b"this is not a database at all" * 100)
    with pytest.raises(StoreError, match="cannot open"):
        Store.open(f"sqlite:///{junk}")
    other = tmp_path / "other.db"
    with sqlite3.connect(other) as con:
        con.execute("CREATE TABLE stuff (x)")
    with pytest.raises(StoreError, match="not a tentacle results database"):
        Store.open(f"sqlite:///{other}")
    with pytest.raises(StoreError, match="not an SQLAlchemy URL"):
        Store.open("results.db")


def test_a_proposed_trial_is_settled_too(store: Store) -> None:
    # Written before the rig ran it, then the process died: it must not stay open.
    c = store.create_campaign("p", "name: p\n", "h", "0.1.0")
    tid = store.begin_trial(c.id, 0, 1.0, 10.0, None, {}, status="proposed")
    assert store.settle_running(c.id) == [tid]
    assert store.trial(tid).status == "interrupted"


def test_every_link_fault_counter_is_stored(store: Store) -> None:
    c = store.create_campaign("q", "name: q\n", "h", "0.1.0")
    tid = store.begin_trial(c.id, 0, 1.0, 10.0, None, None)
    counts = {
        "frames_expected": 1000,
        "frames_received": 991,
        "frames_dropped": 9,
        "crc_errors": 2,
        "resyncs": 3,
        "stalls": 1,
        "reconnects": 4,
    }
    quality = RecordingQuality(**counts, servo_tracking_error_rad=0.01, valid=False)
    store.finish_trial(tid, "failed", reason="stall", quality=quality)
    t = store.trials(c.id)[0]
    assert {name: getattr(t, name) for name in counts} == counts
    assert t.quality_valid is False


def test_completed_trial_with_a_nan_objective_is_refused(store: Store) -> None:
    c = store.create_campaign("nan", "name: nan\n", "h", "0.1.0")
    tid = store.begin_trial(c.id, 0, 1.0, 10.0, None, None)
    with pytest.raises(ValueError, match="objective"):
        store.finish_trial(tid, "completed", objective=float("nan"))
    # A failed trial may carry no usable value: it is stored as NULL.
    store.finish_trial(tid, "failed", objective=float("nan"), reason="objective not finite")
    assert store.trials(c.id)[0].objective is None


@pytest.mark.parametrize("url", ["nosuchdialect://host/db", "sqlite+nosuchdriver:///x.db"])
def test_unusable_url_is_a_store_error_not_a_traceback(url: str) -> None:
    # No such dialect or driver exists in SQLAlchemy: the CLI must get a StoreError (exit 2).
    with pytest.raises(StoreError, match="cannot use this URL"):
        Store.open(url)


@pytest.mark.parametrize(
    "array",
    [
        np.array([0.1, -0.0, np.nan, np.inf, 1e-308, 5e-324]),
        np.arange(12, dtype=np.int32).reshape(3, 4),
        np.arange(12, dtype=">i8").reshape(4, 3),  # big-endian survives as big-endian
        np.asfortranarray(np.arange(6, dtype=np.float32).reshape(2, 3)),
        np.array([1 + 2j, -3.5j], dtype=np.complex128),
        np.array([True, False, True]),
        np.array(3.25),
        np.zeros((0, 3)),
        np.frombuffer(b'{"a": 1}', dtype=np.uint8),
    ],
)
def test_blobs_round_trip_bit_exact(array: np.ndarray) -> None:
    back = decode_npy(encode_npy(array))
    assert back.dtype == array.dtype
    assert back.shape == array.shape
    assert back.tobytes(order="A") == array.tobytes(order="A")


def test_object_arrays_and_pickles_are_refused() -> None:
    with pytest.raises(ValueError, match="no pickle"):
        encode_npy(np.array([{"a": 1}, None], dtype=object))
    buf = io.BytesIO()
    np.save(buf, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(ValueError, match="refused"):
        decode_npy(buf.getvalue())
    with pytest.raises(ValueError, match=r"not a \.npy"):
        decode_npy(pickle.dumps([1, 2, 3]))


def test_stored_pickle_is_refused_on_read(store: Store, sql: Raw) -> None:
    c = store.create_campaign("c", "name: c\n", "h", "0.1.0")
    tid = store.begin_trial(c.id, 0, 1.0, 10.0, None, {})
    buf = io.BytesIO()
    np.save(buf, np.array([object()], dtype=object), allow_pickle=True)
    sql(
        "INSERT INTO blobs (trial_id, name, dtype, shape, data) VALUES (?, ?, ?, ?, ?)",
        (tid, "recording.evil", "|O", "[1]", buf.getvalue()),
    )
    with pytest.raises(ValueError, match="refused"):
        store.blobs(tid)


def test_trial_round_trip(store: Store, sql: Raw) -> None:
    c = store.create_campaign("c", "name: c\n", "h" * 64, "0.1.0")
    proposal = {
        "phase": "model",
        "acquisition_value": 0.12,
        "posterior_mean": 0.5,
        "posterior_std": 0.05,
        "overexploit_retries": 2,
        "fit_seconds": 0.2,
        "generation_seconds": 0.1,
        "hyperparameters": {"lengthscale": [0.3, 0.4]},
    }
    tid = store.begin_trial(c.id, 0, 1.28, 20.0, 0.4, proposal)
    rec = make_recording()
    shape = Shape()
    store.finish_trial(
        tid,
        "completed",
        recording=rec,
        shape=shape,
        scores={"twi": 0.58, "tip_deflection_rad": 0.25, "thrust_mean_n": 0.03},
        objective=0.58,
        estimator_hash="e" * 64,
    )
    (t,) = store.trials(c.id)
    assert (t.index, t.attempt, t.status) == (0, 1, "completed")
    assert (t.frequency_hz, t.amplitude_deg, t.ratio) == (1.28, 20.0, 0.4)
    assert (t.twi, t.tip_deflection_rad, t.thrust_mean_n, t.objective) == (0.58, 0.25, 0.03, 0.58)
    # The twin's truth came with the recording.
    assert (t.truth_twi, t.truth_tip_deflection_rad, t.truth_thrust_mean_n) == (0.61, 0.27, 0.031)
    assert (t.frames_dropped, t.crc_errors, t.resyncs, t.quality_valid) == (3, 2, 1, True)
    assert t.proposal_phase == "model" and t.overexploit_retries == 2
    assert t.proposal_seconds == pytest.approx(0.3)
    assert t.proposal["hyperparameters"] == {"lengthscale": [0.3, 0.4]}
    # Device duration from the device clock: (n - 1) samples at 500 Hz.
    assert t.duration_seconds == pytest.approx(199 / 500)
    assert t.wall_seconds is not None and t.wall_seconds >= 0
    back = store.load_recording(tid)
    for name in ("t_s", "measured_angle_rad", "pressure_kpa", "pressure_counts", "load_counts"):
        a, b = getattr(rec, name), getattr(back, name)
        assert a.dtype == b.dtype and a.tobytes() == b.tobytes()
    assert back.waveform == rec.waveform
    assert back.sample_rate_hz == 500.0 and back.source == rec.source
    blobs = store.blobs(tid, "shape.")
    assert blobs["shape.q"].tobytes() == shape.q.tobytes()
    assert np.array_equal(store.blobs(tid, "truth.")["truth.q"], rec.truth.q)
    # typed columns, queryable without the Store
    assert sql("SELECT twi, status FROM trials") == [(0.58, "completed")]


def test_hardware_trial_has_no_truth(store: Store) -> None:
    c = store.create_campaign("hw", "name: hw\n", "h", "0.1.0")
    tid = store.begin_trial(c.id, 0, 1.0, 10.0, None, None)
    store.finish_trial(tid, "completed", recording=make_recording(truth=False), scores={"twi": 1})
    (t,) = store.trials(c.id)
    assert not t.has_truth and t.truth_twi is None
    assert store.blobs(tid, "truth.") == {}


# The database itself fails the write half-way: recording blobs are inserted before shape.q.
FAILING_TRIGGER = {
    "sqlite": [
        "CREATE TRIGGER fail_shape BEFORE INSERT ON blobs WHEN NEW.name = 'shape.q' "
        "BEGIN SELECT RAISE(ABORT, 'disk says no'); END"
    ],
    "postgresql": [
        "CREATE FUNCTION fail_shape() RETURNS trigger LANGUAGE plpgsql AS $$ BEGIN "
        "IF NEW.name = 'shape.q' THEN RAISE EXCEPTION 'disk says no'; END IF; "
        "RETURN NEW; END $$",
        "CREATE TRIGGER fail_shape BEFORE INSERT ON blobs FOR EACH ROW "
        "EXECUTE FUNCTION fail_shape()",
    ],
}
DROP_TRIGGER = {
    "sqlite": "DROP TRIGGER fail_shape",
    "postgresql": "DROP FUNCTION fail_shape CASCADE",
}


def test_finish_trial_is_atomic(store: Store, sql: Raw, backend: str) -> None:
    c = store.create_campaign("c", "name: c\n", "h", "0.1.0")
    tid = store.begin_trial(c.id, 0, 1.0, 10.0, None, {})
    for statement in FAILING_TRIGGER[backend]:
        sql(statement)
    with pytest.raises(Exception, match="disk says no"):
        store.finish_trial(
            tid, "completed", recording=make_recording(), shape=Shape(), scores={"twi": 0.5}
        )
    assert sql("SELECT status, twi, finished_at FROM trials") == [("running", None, None)]
    assert sql("SELECT count(*) FROM blobs") == [(0,)]
    sql(DROP_TRIGGER[backend])
    # An array that cannot be stored without pickle fails before anything is written.
    bad = Shape()
    bad.q = np.array([None, 1], dtype=object)
    with pytest.raises(ValueError, match="no pickle"):
        store.finish_trial(tid, "completed", recording=make_recording(), shape=bad)
    assert sql("SELECT status FROM trials") == [("running",)]
    assert sql("SELECT count(*) FROM blobs") == [(0,)]
    store.finish_trial(tid, "completed", recording=make_recording(), shape=Shape())
    assert store.trials(c.id)[0].status == "completed"
    with pytest.raises(ValueError, match="already closed"):
        store.finish_trial(tid, "failed")


def test_settle_running_and_attempts(store: Store) -> None:
    c = store.create_campaign("c", "name: c\n", "h", "0.1.0")
    done = store.begin_trial(c.id, 0, 1.0, 10.0, None, {})
    store.finish_trial(done, "completed", scores={"twi": 0.3})
    left = store.begin_trial(c.id, 1, 2.0, 10.0, None, {})
    assert store.settle_running(c.id) == [left]
    assert store.settle_running(c.id) == []
    again = store.begin_trial(c.id, 1, 2.0, 10.0, None, {})
    rows = store.trials(c.id)
    assert [(t.index, t.attempt, t.status) for t in rows] == [
        (0, 1, "completed"),
        (1, 1, "interrupted"),
        (1, 2, "running"),
    ]
    # The status is the status; the reason does not repeat it ("interrupted: interrupted: ...").
    assert rows[1].reason == "found running at start-up"
    assert store.trial_by_index(c.id, 1).id == again
    store.mark_trial(again, "abandoned", "servo could not follow")
    assert store.trial(again).status == "abandoned"
    with pytest.raises(ValueError, match="status"):
        store.mark_trial(again, "exploded", "no")
    with pytest.raises(ValueError, match="already exists"):
        store.create_campaign("c", "name: c\n", "h", "0.1.0")


def test_non_finite_scores_are_stored_as_null_not_nan(store: Store) -> None:
    c = store.create_campaign("c", "name: c\n", "h", "0.1.0")
    tid = store.begin_trial(c.id, 0, 1.0, 10.0, None, {})
    store.finish_trial(tid, "failed", reason="scoring failed", scores={"twi": float("nan")})
    assert store.trials(c.id)[0].twi is None
    with pytest.raises(ValueError, match="frequency_hz"):
        store.begin_trial(c.id, 1, float("nan"), 10.0, None, {})


def test_a_reader_never_blocks_the_writer(sqlite_store: Store, db: Path) -> None:
    store = sqlite_store
    c = store.create_campaign("c", "name: c\n", "h", "0.1.0")
    reader = raw_transaction(db, "BEGIN")
    assert reader.execute("SELECT count(*) FROM trials").fetchone() == (0,)  # holds a snapshot
    # Without WAL this commit would need the lock the reader's snapshot holds and fail with
    # "database is locked" after the busy timeout; in WAL mode it simply goes through.
    tid = store.begin_trial(c.id, 0, 1.0, 10.0, None, {})
    store.finish_trial(tid, "completed", recording=make_recording(), scores={"twi": 0.4})
    # The reader still sees its own consistent snapshot, then the new row once it ends.
    assert reader.execute("SELECT count(*) FROM trials").fetchone() == (0,)
    reader.execute("COMMIT")
    assert reader.execute("SELECT count(*) FROM trials").fetchone() == (1,)
    reader.close()


def test_a_writer_mid_transaction_does_not_block_readers(sqlite_store: Store, db: Path) -> None:
    store = sqlite_store
    c = store.create_campaign("c", "name: c\n", "h", "0.1.0")
    writer = raw_transaction(db, "BEGIN IMMEDIATE")
    writer.execute(
        'INSERT INTO trials (campaign_id, "index", attempt, status, frequency_hz, '
        "amplitude_deg, offset_deg) VALUES (?, 5, 1, 'running', 1.0, 10.0, 0.0)",
        (c.id,),
    )
    result: list[int] = []
    th = threading.Thread(target=lambda: result.append(len(store.trials(c.id))))
    th.start()
    th.join(timeout=5.0)
    assert not th.is_alive(), "a reader waited on the writer"
    assert result == [0]  # the uncommitted row is invisible
    writer.execute("COMMIT")
    writer.close()
    assert len(store.trials(c.id)) == 1


def test_rescore_is_kept_beside_the_original(store: Store) -> None:
    c = store.create_campaign("c", "name: c\n", "h", "0.1.0")
    tid = store.begin_trial(c.id, 0, 1.0, 10.0, None, {})
    store.finish_trial(tid, "completed", scores={"twi": 0.5}, objective=0.5, estimator_hash="a")
    store.add_rescore(tid, "b" * 64, "other.safetensors", scores={"twi": 0.7}, shape=Shape())
    store.add_rescore(tid, "b" * 64, "other.safetensors", scores={"twi": 0.8}, shape=Shape())
    (orig,) = store.trials(c.id)
    assert (orig.twi, orig.estimator_hash) == (0.5, "a")
    (rs,) = store.rescores(c.id)
    assert (rs.twi, rs.estimator_hash) == (0.8, "b" * 64)
    assert list(store.blobs(tid, "rescore.")) == [
        f"rescore.{'b' * 16}.shape.q",
        f"rescore.{'b' * 16}.shape.t_s",
    ]


def test_extend_keeps_config_history(store: Store) -> None:
    c = store.create_campaign("c", "name: c\nbudget: {max_trials: 1}\n", "h1", "0.1.0")
    store.update_campaign_config(c.id, "name: c\nbudget: {max_trials: 9}\n", "h2", "0.1.0")
    assert store.get_campaign("c").config_hash == "h2"
    assert [h["config_hash"] for h in store.config_history(c.id)] == ["h1", "h2"]
    assert [h["reason"] for h in store.config_history(c.id)] == ["created", "extended"]
    store.set_campaign_status(c.id, "completed", "budget reached")
    assert store.get_campaign("c").status == "completed"
    assert store.get_campaign("nope") is None


WRITER = """
import sys
import numpy as np
from orchestrator.store import Store
from tests.testing.recordings import Shape, make_recording

store = Store.open(sys.argv[1])
c = store.create_campaign("crash", "name: crash\\n", "h", "0.1.0")
rec = make_recording(5000)
i = 0
while True:
    tid = store.begin_trial(c.id, i, 1.0, 10.0, None, {})
    print(i, flush=True)
    store.finish_trial(tid, "completed", recording=rec, shape=Shape(2000), scores={"twi": 0.5})
    i += 1
"""


def test_kill_9_mid_write_leaves_whole_trials_only(db: Path) -> None:
    root = Path(__file__).resolve().parents[3]
    proc = subprocess.Popen(
        [sys.executable, "-c", WRITER, f"sqlite:///{db}"],
        cwd=root,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    for _ in range(6):  # let it commit a few trials, then kill it while it writes the next
        proc.stdout.readline()
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    with raw(db) as con:
        assert con.execute("PRAGMA integrity_check").fetchone() == ("ok",)
        rows = con.execute(
            "SELECT t.status, t.twi, count(b.id) FROM trials t LEFT JOIN blobs b "
            "ON b.trial_id = t.id GROUP BY t.id ORDER BY t.id"
        ).fetchall()
    completed = [r for r in rows if r[0] == "completed"]
    assert len(completed) >= 5
    n_blobs = completed[0][2]
    assert n_blobs > 0
    # Every trial is either whole (all its blobs and its score) or untouched (running, none).
    assert all(r == ("completed", 0.5, n_blobs) or r == ("running", None, 0) for r in rows)
    assert sum(r[0] == "running" for r in rows) <= 1
    with Store.open(f"sqlite:///{db}") as store:  # and the database opens and settles
        assert len(store.settle_running(store.get_campaign("crash").id)) <= 1
