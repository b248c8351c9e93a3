"""The researcher in the loop (issue 28): ``tentacle enqueue`` and the approval gate.

Independent truths: the campaigns are real ``tentacle run`` processes (one rig, or two
``--worker`` processes on PostgreSQL) on the simulated rig; ``enqueue`` and ``approve`` are
second processes, as from another computer; what they all left is read back with sqlite3 or
psycopg directly (no Store); the speed limit is the closed form 4*A*f.
"""

from __future__ import annotations

import json
import sqlite3
import subprocess
from pathlib import Path
from typing import Any

import pytest

from tests.testing.campaign import write_campaign
from tests.testing.cli import finished, run, tentacle
from tests.testing.postgres import PostgresServer
from tests.testing.workers import Rows, wait_until

TRIALS = (
    'SELECT t.id, t."index", t.attempt, t.status, t.frequency_hz, t.amplitude_deg, '
    't.proposal_phase, t.reason, t.started_at FROM trials t ORDER BY t."index", t.attempt'
)
WAITING = (
    'SELECT a.trial_id, a."index", a.frequency_hz, a.amplitude_deg FROM trial_approvals a '
    "JOIN trials t ON t.id = a.trial_id WHERE a.state = 'waiting' AND t.status = 'proposed'"
)


class Campaign:
    """One campaign run as real processes: one rig on SQLite, or two workers on PostgreSQL."""

    def __init__(self, backend: str, folder: Path, request: pytest.FixtureRequest) -> None:
        self.folder = folder
        self.workers = backend == "postgresql"
        if self.workers:
            server: PostgresServer = request.getfixturevalue("postgres_server")
            self.db = str(request.getfixturevalue("postgres_url"))
            self.rows = Rows(server, self.db, folder)
        else:
            self.db = f"sqlite:///{folder / 'r.db'}"
            self.rows = Rows(None, self.db, folder)
        self.procs: list[subprocess.Popen[str]] = []

    def write(self, **sections: Any) -> Path:
        budget = {"max_concurrent": 2} if self.workers else {}
        return write_campaign(
            self.folder, name="lab", budget={**sections.pop("budget", {}), **budget}, **sections
        )

    def start(self, path: Path) -> None:
        names = ("a", "b") if self.workers else (None,)
        for name in names:
            argv = ["run", str(path), "--db", self.db]
            self.procs.append(
                tentacle(*argv, *(("--worker", name) if name else ()), cwd=self.folder)
            )

    def trials(self) -> list[dict[str, Any]]:
        keys = ("id", "index", "attempt", "status", "f", "a", "phase", "reason", "started")
        return [dict(zip(keys, r, strict=True)) for r in self.rows(TRIALS)]

    def cli(self, *argv: str) -> tuple[int, str, str]:
        return finished(tentacle(*argv, "--db", self.db, cwd=self.folder))

    def finish(self) -> list[tuple[int, str, str]]:
        return [finished(p, timeout=400) for p in self.procs]


def audit_entries(run_: Campaign) -> list[dict[str, Any]]:
    """`results audit lab --json`, checked against who this process is (getpass, socket)."""
    import getpass
    import socket

    rc, out, err = run_.cli("results", "audit", "lab", "--json")
    assert rc == 0, err
    entries = json.loads(out)["audit"]
    for e in entries:
        assert (e["user"], e["host"]) == (getpass.getuser(), socket.gethostname())
        assert e["at"]
    return entries


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_an_enqueue_from_a_second_process_is_the_next_trial(
    backend: str, tmp_path: Path, request: pytest.FixtureRequest
) -> None:
    run_ = Campaign(backend, tmp_path, request)
    # Real-time trials of 15 cycles (several seconds): the enqueue lands while they run.
    path = run_.write(query="&realtime=1", trials=4, cycles=15)
    run_.start(path)
    busy = 2 if run_.workers else 1  # every rig mid-trial: no claim is being decided
    wait_until(
        lambda: len([t for t in run_.trials() if t["status"] == "running"]) == busy, run_.procs
    )
    before = run_.trials()
    argv = ("enqueue", "lab", "--frequency", "2", "--amplitude-deg", "20", "--note", "by hand")
    rc, out, err = run_.cli(*argv, "--json")
    assert rc == 0, err
    assert json.loads(out)["position"] == 1 and "@" in json.loads(out)["enqueued_by"]
    assert len(run_.trials()) == len(before), "a trial started while the enqueue ran"
    results = run_.finish()
    for rc, _, err in results:
        assert rc == 0, err[-3000:]
        assert "Traceback" not in err
    trials = run_.trials()
    nxt = [t for t in trials if t["index"] == max(b["index"] for b in before) + 1]
    assert [(t["f"], t["a"], t["phase"]) for t in nxt] == [(2.0, 20.0, "enqueued")]
    # Taken once, by that trial; every other trial is the optimiser's.
    taken = run_.rows("SELECT trial_id, note FROM queued_settings")
    assert taken == [(nxt[0]["id"], "by hand")]
    assert [t["phase"] for t in trials].count("enqueued") == 1
    assert sorted({t["index"] for t in trials if t["status"] == "completed"}) == [0, 1, 2, 3]
    (entry,) = audit_entries(run_)
    assert entry["action"] == "enqueue" and entry["trial_index"] is None
    assert "2 Hz" in entry["detail"] and "20 deg" in entry["detail"]


def _waiting(run_: Campaign, seen: set[int]) -> list[tuple[Any, ...]]:
    return [w for w in run_.rows(WAITING) if w[1] not in seen]


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_the_approval_gate_approve_reject_and_time_out(
    backend: str, tmp_path: Path, request: pytest.FixtureRequest
) -> None:
    run_ = Campaign(backend, tmp_path, request)
    path = run_.write(trials=6, cycles=2, optimiser={"approve": True, "approve_timeout_s": 20})
    run_.start(path)
    # 1. A proposal waits: its trial is proposed, nothing of it sent to the rig.
    first = wait_until(lambda: _waiting(run_, set()), run_.procs)
    assert all(t["status"] == "proposed" and t["started"] is None for t in run_.trials())
    rc, _, err = run_.cli("approve", "lab")
    assert rc == 0, err
    wait_until(
        lambda: {t["id"] for t in run_.trials() if t["status"] == "completed"} >= {first[0][0]},
        run_.procs,
    )
    # 2. The next proposal is rejected with a reason: closed abandoned, never proposed again.
    seen = {w[1] for w in first}
    wait_until(lambda: _waiting(run_, seen), run_.procs)
    (trial_id, index, f, a) = _waiting(run_, seen)[0]
    rc, _, err = run_.cli(
        "approve", "lab", "--reject", "a bubble on sensor 2", "--trial", str(index)
    )
    assert rc == 0, err
    # 3. Nobody answers again: each process pauses after approve_timeout_s (exit 3).
    results = run_.finish()
    for rc, _, err in results:
        assert rc == 3, err[-3000:]
        assert "no approval within optimiser.approve_timeout_s = 20 s" in err
        assert "Traceback" not in err
    trials = run_.trials()
    (rejected,) = [t for t in trials if t["id"] == trial_id]
    assert rejected["status"] == "abandoned"
    assert "rejected by " in rejected["reason"] and "a bubble on sensor 2" in rejected["reason"]
    later = [t for t in trials if t["index"] > index]
    assert later and all((t["f"], t["a"]) != (f, a) for t in later)
    assert all(t["status"] in ("completed", "abandoned", "interrupted") for t in trials)
    approved = {
        r[0] for r in run_.rows("SELECT trial_id FROM trial_approvals WHERE state = 'approved'")
    }
    assert first[0][0] in approved
    assert {t["status"] for t in trials if t["id"] in approved} == {"completed"}
    timed_out = run_.rows("SELECT trial_id FROM trial_approvals WHERE state = 'timed_out'")
    assert timed_out and all(
        t["status"] == "interrupted" for t in trials if (t["id"],) in timed_out
    )
    assert run_.rows("SELECT status FROM campaigns") == [("stopped",)]
    decided = run_.rows(
        "SELECT state, decided_by FROM trial_approvals WHERE decided_by IS NOT NULL"
    )
    assert {s for s, _ in decided} == {"approved", "rejected"}
    assert all("@" in by for _, by in decided)  # who: user@host
    # The audit log lists the approval and the rejection, each with its slot, who and when.
    log = [(e["action"], e["trial_index"]) for e in audit_entries(run_)]
    assert ("reject", index) in log and ("approve", first[0][1]) in log
    assert [a for a, _ in log].count("reject") == 1


# ---------------------------------------------------------------------------- refusals


def _stored_campaign(folder: Path, **sections: Any) -> str:
    """A campaign in a fresh database, as a first run leaves it (no trial run)."""
    from orchestrator import __version__
    from orchestrator.config import config_hash, load_campaign
    from orchestrator.store import Store

    path = write_campaign(folder, name="lab", **sections)
    url = f"sqlite:///{folder / 'r.db'}"
    store = Store.open(url)
    try:
        store.create_campaign(
            "lab", path.read_text(), config_hash(load_campaign(path)), __version__
        )
    finally:
        store.close()
    return url


@pytest.mark.parametrize(
    ("frequency", "amplitude", "words"),
    [
        ("9", "20", "above the rig's limit (rig.limits.max_frequency_hz = 8)"),
        ("2", "15", "outside the campaign's search space"),  # 15 deg is not a listed value
        ("0.5", "20", "outside the campaign's search space"),  # below 0.3 f0 = 0.96 Hz
        ("2.5", "30", "faster than the servo may move (4*A*f = 300 deg/s"),  # limit 250
        ("nan", "20", "--frequency: must be a finite number"),
    ],
)
def test_an_enqueue_outside_the_space_or_the_rig_is_refused_and_writes_nothing(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, frequency: str, amplitude: str, words: str
) -> None:
    url = _stored_campaign(tmp_path, rig={"limits": {"max_speed_deg_s": 250}})
    argv = ("enqueue", "lab", "--frequency", frequency, "--amplitude-deg", amplitude, "--db", url)
    rc, _, err = run(capsys, *argv)
    assert rc == 2
    assert words in " ".join(err.split()) and "Traceback" not in err
    con = sqlite3.connect(f"file:{tmp_path / 'r.db'}?mode=ro", uri=True)
    try:
        assert con.execute("SELECT count(*) FROM queued_settings").fetchone() == (0,)
    finally:
        con.close()


def test_approve_with_nothing_waiting_says_so(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    url = _stored_campaign(tmp_path)
    rc, _, err = run(capsys, "approve", "lab", "--db", url)
    assert rc == 2 and "no proposal of campaign 'lab' waits for approval" in err
    rc, _, err = run(capsys, "approve", "lab", "--reject", " ", "--db", url)
    assert rc == 2 and "--reject: give a reason" in err


# ---------------------------------------------------------------------------- resume


def _extended_with_researcher_changes(
    capsys: pytest.CaptureFixture[str], folder: Path, kill: bool
) -> Path:
    """Two trials; then trial 1 excluded, two earlier trials imported from a CSV and a
    setting enqueued; then the campaign extended to seven (killed with SIGKILL once three
    trials completed, and resumed, when ``kill``): the database."""
    import csv
    import math
    import signal

    from tests.testing.campaign import rows, wait_for

    write_campaign(folder, name="lab", trials=2, cycles=2)
    rc, _, err = finished(tentacle("run", str(folder / "campaign.yaml"), cwd=folder))
    assert rc == 0, err[-3000:]
    db = folder / "r.db"
    earlier = folder / "earlier.csv"
    with earlier.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["status", "frequency_hz", "amplitude_rad", "twi"])
        w.writeheader()
        w.writerow(
            {
                "status": "completed",
                "frequency_hz": 1.2,
                "amplitude_rad": math.radians(10),
                "twi": 0.31,
            }
        )
        w.writerow(
            {
                "status": "completed",
                "frequency_hz": 2.4,
                "amplitude_rad": math.radians(30),
                "twi": 0.62,
            }
        )
    for argv in (
        ("results", "exclude", "lab", "1", "--reason", "a bubble on sensor 2"),
        ("results", "import", "lab", str(earlier)),
        ("enqueue", "lab", "--frequency", "2", "--amplitude-deg", "20"),
    ):
        # The same main as a second process, in this one: the runs above and below are the
        # real processes whose trials are compared.
        rc, _, err = run(capsys, *argv, "--db", str(db))
        assert rc == 0, (argv, err[-3000:])
    path = write_campaign(folder, name="lab", trials=7, cycles=2)
    proc = tentacle("run", str(path), "--resume", "--extend", cwd=folder)
    if kill:
        wait_for(lambda: len(rows(db, "status = 'completed'")) >= 6, proc)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
        assert len(rows(db, "status = 'completed'")) < 9  # it really was cut short
        proc = tentacle("resume", "lab", "--db", f"sqlite:///{db}", cwd=folder)
    rc, _, err = finished(proc)
    assert rc == 0, err[-3000:]
    return db


@pytest.mark.slow
def test_a_resume_after_researcher_changes_proposes_what_the_uninterrupted_run_did(
    tmp_path_factory: pytest.TempPathFactory, capsys: pytest.CaptureFixture[str]
) -> None:
    """An exclusion, an import and an enqueue between runs, then a kill -9 and a resume: the
    trials are those of the campaign that was never killed."""
    from tests.testing.campaign import COMPARED, decision, final_attempts

    want = final_attempts(
        _extended_with_researcher_changes(capsys, tmp_path_factory.mktemp("whole"), False)
    )
    got = final_attempts(
        _extended_with_researcher_changes(capsys, tmp_path_factory.mktemp("killed"), True)
    )
    phases = [r["proposal_phase"] for r in want]
    assert phases[2:5] == ["imported", "imported", "enqueued"]
    assert phases.count("enqueued") == 1
    assert (want[4]["frequency_hz"], want[4]["amplitude_deg"]) == (2.0, 20.0)
    # Seven trials ran here (imports count toward no budget): slots 0-1, then 4-9.
    assert len(want) == 9
    assert [[r[k] for k in COMPARED] for r in got] == [[r[k] for k in COMPARED] for r in want]
    ran = [i for i, phase in enumerate(phases) if phase != "imported"]
    assert [decision(got[i]) for i in ran] == [decision(want[i]) for i in ran]
    # The imported rows keep their provenance: the same file content and row, each run's path.
    for i in set(range(len(want))) - set(ran):
        g, w = decision(got[i])["imported"], decision(want[i])["imported"]
        assert (g["sha256"], g["row"]) == (w["sha256"], w["row"])
