"""End to end on the simulated rig: the real serial driver, simulated firmware, frozen
estimator, optimiser, metrics and store, driven the way a user drives them.

Independent truths: the database is read with Python's own ``sqlite3`` (not the Store), the
process is killed and interrupted with real signals, exit statuses are the shell's, and the
resumed campaign is compared bit for bit with one that never stopped.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.testing.campaign import (
    COMPARED,
    campaign_status,
    campaign_yaml,
    decision,
    final_attempts,
    rows,
    wait_for,
    write_campaign,
)
from tests.testing.cli import env, finished, tentacle


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One uninterrupted campaign, run in this process: the truth resume is held to."""
    from orchestrator.campaign.runner import run_file
    from orchestrator.console.display import CampaignDisplay

    folder = tmp_path_factory.mktemp("reference")
    path = write_campaign(folder)
    with open(os.devnull, "w") as sink:
        outcome = run_file(path, display=CampaignDisplay(stream=sink, live=False))
    assert outcome.exit_code == 0, outcome.stop_reason
    return folder / "r.db"


# ---------------------------------------------------------------------------- budget


@pytest.mark.slow
def test_campaign_runs_to_its_budget(reference: Path) -> None:
    trials = rows(reference)
    assert [r["idx"] for r in trials] == list(range(6))
    assert {r["status"] for r in trials} == {"completed"}
    assert campaign_status(reference)[0] == "completed"
    assert "budget reached: 6 trials" in campaign_status(reference)[1]
    # bayesopt's recipe: the initial design first, then the model.
    assert [r["proposal_phase"] for r in trials] == ["initial"] * 3 + ["model"] * 3
    for r in trials:
        assert 0.0 <= r["twi"] <= 1.0 and 0.0 <= r["truth_twi"] <= 1.0
        assert r["objective"] == r["twi"]
        assert r["estimator_hash"] and r["quality_valid"] == 1
        # Every proposal is inside the space and the servo's speed limit (4 A f <= 720 deg/s).
        assert 0.3 * 3.2 - 1e-9 <= r["frequency_hz"] <= 0.8 * 3.2 + 1e-9
        assert r["amplitude_deg"] in (10.0, 20.0, 30.0)
        assert 4 * r["amplitude_deg"] * r["frequency_hz"] <= 720.0
    log = (reference.parent / "r.log").read_text()
    assert log.count("e2e: trial ") >= 12  # a start and an end line per trial


# ---------------------------------------------------------------------------- kill -9


@pytest.mark.slow
def test_kill9_mid_campaign_then_resume_is_identical(reference: Path, tmp_path: Path) -> None:
    path = write_campaign(tmp_path)
    db = tmp_path / "r.db"
    proc = tentacle("run", str(path), cwd=tmp_path)
    wait_for(lambda: len(rows(db, "status = 'completed'")) >= 2, proc)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    assert len(rows(db)) < 6  # it really was killed before the end

    # Resumed by name, from the campaign file the database keeps (not the file on disk).
    path.unlink()
    rc, _, err = finished(tentacle("resume", "e2e", "--db", f"sqlite:///{db}", cwd=tmp_path))
    assert rc == 0, err[-3000:]
    got, want = final_attempts(db), final_attempts(reference)
    assert [[r[k] for k in COMPARED] for r in got] == [[r[k] for k in COMPARED] for r in want]
    assert [decision(r) for r in got] == [decision(r) for r in want]
    # The twin's own truth: equal to float precision (its float64 path between processes is
    # not guaranteed bit-exact, the measured, quantised counts are).
    for g, w in zip(got, want, strict=True):
        assert g["truth_twi"] == pytest.approx(w["truth_twi"], rel=1e-6)
    assert {r["status"] for r in got} == {"completed"}
    # A trial cut by the kill is kept, settled as interrupted, and its slot re-run.
    for r in rows(db, "status = 'interrupted'"):
        assert "running at start-up" in str(r["reason"])


# ---------------------------------------------------------------------------- faults


@pytest.mark.slow
def test_injected_rig_faults_are_retried_and_never_reach_the_model(tmp_path: Path) -> None:
    from orchestrator.campaign.runner import run_file
    from orchestrator.console.display import CampaignDisplay

    # 9.5% of data frames dropped and 0.02% of bytes corrupted (the driver invalidates a trial
    # past 10% lost samples, so some trials fail and some pass), and a 3 s stall 8 s into the
    # stream (past the driver's 2 s stall limit): every kind of failure, then retries.
    query = "&drop=0.095&garbage=0.0002&stall_after=8&stall_for=3"
    path = write_campaign(tmp_path, query=query, trials=4, consecutive=8)
    with open(os.devnull, "w") as sink:
        outcome = run_file(path, display=CampaignDisplay(stream=sink, live=False))
    assert outcome.exit_code == 0, outcome.stop_reason
    db = tmp_path / "r.db"
    attempts = rows(db)
    failed = [r for r in attempts if r["status"] == "failed"]
    assert failed, "the injected faults should have failed some attempts"
    reasons = " ".join(str(r["reason"]) for r in failed)
    assert "samples lost" in reasons and "StallError" in reasons  # both kinds were hit
    for r in failed:
        assert r["reason"] and ("invalid recording" in r["reason"] or "rig:" in r["reason"])
        # Retried at the same slot with the same setting (or given up after the retries).
        later = [a for a in attempts if a["idx"] == r["idx"] and a["attempt"] > r["attempt"]]
        for a in later:
            assert (a["frequency_hz"], a["amplitude_deg"]) == (
                r["frequency_hz"],
                r["amplitude_deg"],
            )
    assert sum(r["crc_errors"] or 0 for r in attempts) > 0
    # Never reaching the model: each new proposal was fitted on exactly the trials completed
    # before it, not on one failed attempt.
    completed_before = 0
    for index in sorted({r["idx"] for r in attempts}):
        slot = [a for a in attempts if a["idx"] == index]
        assert json.loads(slot[0]["proposal_json"])["n_observations"] == completed_before
        completed_before += slot[-1]["status"] == "completed"
    for r in attempts:
        if r["status"] == "completed":
            assert r["quality_valid"] == 1 and r["objective"] is not None


# ---------------------------------------------------------------------------- Ctrl-C


def _start_realtime(tmp_path: Path) -> tuple[subprocess.Popen[str], Path]:
    # realtime=1: device time runs at wall speed, so a trial lasts long enough to be hit.
    path = write_campaign(tmp_path, query="&realtime=1", trials=5)
    return tentacle("run", str(path), cwd=tmp_path), tmp_path / "r.db"


def _on_the_rig(tmp_path: Path) -> tuple[subprocess.Popen[str], Path, Path, dict[str, object]]:
    """A real-time campaign whose rig is connected: (process, database, log, running trial)."""
    proc, db = _start_realtime(tmp_path)
    log = tmp_path / "r.log"
    wait_for(lambda: log.exists() and "rig connected" in log.read_text(), proc)
    return proc, db, log, rows(db, "status = 'running'")[0]


@pytest.mark.slow
def test_first_ctrl_c_finishes_the_trial_then_stops(tmp_path: Path) -> None:
    proc, db = _start_realtime(tmp_path)
    wait_for(lambda: len(rows(db, "status = 'running'")) == 1, proc)
    running = rows(db, "status = 'running'")[0]
    time.sleep(0.3)
    proc.send_signal(signal.SIGINT)
    rc, _, err = finished(proc)
    assert rc == 130, err[-3000:]  # 128 + SIGINT: stopped by the user, resumable
    assert "Traceback" not in err
    trial = rows(db, f"id = {running['id']}")[0]
    assert trial["status"] == "completed"  # the trial in progress was finished and stored
    # Said on screen at once, before the trial ended: what happens, and what a second press does.
    notice = err.find("Ctrl-C again aborts the trial now: the servo is parked")
    assert 0 <= notice < err.find(f"trial {running['idx']} completed"), err[-3000:]
    assert "the trial in progress will finish and be stored" in err
    assert rows(db, "status = 'running'") == []
    assert len(rows(db)) == running["idx"] + 1  # and no further trial was started
    assert campaign_status(db)[0] == "stopped"


@pytest.mark.slow
def test_sigterm_acts_as_a_first_ctrl_c_even_twice(tmp_path: Path) -> None:
    proc, db, log, running = _on_the_rig(tmp_path)
    proc.send_signal(signal.SIGTERM)
    wait_for(lambda: "SIGTERM received" in log.read_text(), proc)
    proc.send_signal(signal.SIGTERM)  # a service manager repeating itself never aborts a trial
    rc, _, err = finished(proc)
    assert rc == 143, err[-3000:]  # 128 + SIGTERM
    assert rows(db, f"id = {running['id']}")[0]["status"] == "completed"
    assert campaign_status(db)[0] == "stopped"


@pytest.mark.slow
def test_second_ctrl_c_parks_at_once_and_marks_the_trial_interrupted(tmp_path: Path) -> None:
    # Hit the trial while the rig is playing it (the wave lasts seconds at realtime=1).
    proc, db, log, running = _on_the_rig(tmp_path)
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    # A person presses again after seeing the first one taken (two signals sent at once
    # would be merged into one by the operating system).
    wait_for(lambda: "SIGINT received" in log.read_text(), proc)
    proc.send_signal(signal.SIGINT)
    rc, _, err = finished(proc, timeout=60)
    assert rc == 130, err[-3000:]
    assert "Traceback" not in err
    trial = rows(db, f"id = {running['id']}")[0]
    assert trial["status"] == "interrupted"
    assert "second Ctrl-C" in trial["reason"]
    assert campaign_status(db)[0] == "interrupted"
    # The device itself reports the servo at neutral after the abort.
    assert "servo parked: device reports 2048 counts (neutral 2048)" in log.read_text()


class Lines:
    """A process's stderr read line by line as it comes (for waiting on what it says)."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        import threading

        self.lines: list[str] = []
        assert proc.stderr is not None
        stream = proc.stderr
        self._reader = threading.Thread(target=lambda: self.lines.extend(stream), daemon=True)
        self._reader.start()

    def has(self, *words: str) -> bool:
        return any(w in line for line in list(self.lines) for w in words)

    def text(self) -> str:
        self._reader.join(timeout=30)
        return "".join(self.lines)


@pytest.mark.slow
def test_second_ctrl_c_during_a_rig_outage_tells_the_truth_about_the_servo(
    tmp_path: Path,
) -> None:
    # 2 s into the stream (the tare's 1 s, then 1 s into the wave) the port fails for good;
    # the driver spends its 5 s reconnect budget, and that is when the person presses twice.
    path = write_campaign(tmp_path, query="&realtime=1&disconnect_after=2", trials=3)
    proc = tentacle("run", str(path), cwd=tmp_path, stdout=subprocess.DEVNULL)
    err = Lines(proc)
    log = tmp_path / "r.log"
    wait_for(lambda: err.has("rig port lost", "write to the rig failed"), proc, timeout=120)
    proc.send_signal(signal.SIGINT)
    wait_for(lambda: "SIGINT received" in log.read_text(), proc)
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=120) == 130
    text = err.text()
    assert "Traceback" not in text
    (line,) = [x for x in text.splitlines() if "trial 0 interrupted" in x]
    assert "servo not moved" not in line and "servo parked" not in line  # neither is true
    assert "parking the servo failed" in line and "watchdog parks it" in line, line


HARNESS = """
import atexit, os, signal, sys, time

from orchestrator.campaign import runner
from orchestrator.console.display import CampaignDisplay


def press() -> None:
    os.kill(os.getpid(), signal.SIGINT)
    time.sleep(0.05)  # the handler runs at once; a person's presses are apart


class PressingDisplay(CampaignDisplay):
    # Twice as "campaign completed" appears, once more as the display closes.
    def event(self, message, progress):
        super().event(message, progress)
        if message.startswith("campaign completed"):
            press()
            press()

    def __exit__(self, *exc):
        super().__exit__(*exc)
        press()


runner.CampaignDisplay = PressingDisplay
atexit.register(press)  # and once more while the interpreter shuts down (runs last)
from orchestrator.cli import main

sys.argv = ["tentacle", "run", sys.argv[1]]
main()
"""


@pytest.mark.slow
def test_ctrl_c_just_after_the_campaign_completed_prints_no_traceback(tmp_path: Path) -> None:
    path = write_campaign(tmp_path, trials=2)
    rc, _, err = finished(
        subprocess.Popen(
            [sys.executable, "-c", HARNESS, str(path)],
            cwd=tmp_path,
            env=env(),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
    )
    for noise in ("Traceback", "KeyboardInterrupt", "Exception ignored", "TrialAborted"):
        assert noise not in err, err[-3000:]
    # The campaign did complete: its summary is printed and the exit status says so.
    assert rc == 0, err[-3000:]
    assert "e2e: budget reached: 2 trials (2 completed)" in err
    assert campaign_status(tmp_path / "r.db")[0] == "completed"


# ---------------------------------------------------------------------------- bad files


def x_db(**sections: object) -> str:
    """The default campaign into ``sqlite:///x.db``, at most 3 failures in a row."""
    failures = {"max_consecutive": 3}
    return campaign_yaml(database="sqlite:///x.db", failure_budget=failures, **sections)


BAD_FILES = {
    "unknown-key": ("name: x\nbudgett: {max_trials: 3}\n", "did you mean 'budget'"),
    "bad-yaml": ("name: x\nrig: {port: 'sim://dragonskin'\n", "not valid YAML"),
    "wrong-type": (
        x_db(budget={"max_trials": "many"}, protocol={"measured_cycles": 3}),
        "budget.max_trials",
    ),
    # 1 + 1 cycles at 0.8 * 3.2 Hz last 0.78 s: shorter than any estimator window.
    "too-short-for-the-estimator": (
        x_db(budget={"max_trials": 3}, protocol={"measured_cycles": 1}),
        "the estimator needs recordings of at least",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_malformed_campaign_files_exit_2_and_touch_nothing(tmp_path: Path, case: str) -> None:
    text, expected = BAD_FILES[case]
    path = tmp_path / "bad.yaml"
    path.write_text(text.replace(str(tmp_path), "."), encoding="utf-8")
    before = sorted(p.name for p in tmp_path.iterdir())
    rc, out, err = finished(tentacle("run", str(path), cwd=tmp_path), timeout=60)
    assert rc == 2
    err = " ".join(err.split())  # rich wraps long messages
    assert expected in err and re.search(r"bad\.yaml:\d+: ", err)  # file and line
    assert "Traceback" not in err and out == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # no database, no log


@pytest.mark.slow
def test_check_validates_and_talks_to_the_rig_without_moving_it(tmp_path: Path) -> None:
    path = write_campaign(tmp_path)
    rc, out, err = finished(tentacle("check", str(path), "--rig", "--json", cwd=tmp_path))
    assert rc == 0, err
    report = json.loads(out)
    assert report["valid"] and report["name"] == "e2e"
    # 1 + 5 cycles at the lowest frequency, 0.3 * 3.2 Hz, and no waits.
    assert report["trial_seconds_at_lowest_setting"] == pytest.approx(6 / 0.96)
    rig = report["rig"]
    assert "tentacle-sim-fw" in rig["identity"] and "protocol 2" in rig["identity"]
    assert rig["samples"] == 500  # one second at rig.sample_rate_hz = 500
    assert rig["frames_dropped"] == 0 and rig["crc_errors"] == 0 and rig["valid"]
    # At rest the voids read about atmospheric pressure (101.3 kPa) plus a little water.
    for kpa in rig["pressure_kpa_mean"]:
        assert 99.0 < kpa < 104.0
    assert not (tmp_path / "r.db").exists()


@pytest.mark.slow
def test_time_budgets_stop_the_campaign(tmp_path: Path) -> None:
    import datetime as dt

    from orchestrator.campaign.runner import run_file
    from orchestrator.console.display import CampaignDisplay

    sink = open(os.devnull, "w")  # noqa: SIM115 - closed below
    # max_hours: 0.0003 h = 1.08 s of trial wall time; a trial starts only while the trials
    # so far used less than that, so the campaign ends at the first trial that reaches it.
    path = write_campaign(tmp_path)
    text = path.read_text().replace("budget: {max_trials: 6}", "budget: {max_hours: 0.0003}")
    path.write_text(text)
    outcome = run_file(path, display=CampaignDisplay(stream=sink, live=False))
    assert outcome.exit_code == 0 and "0.0003 hours" in outcome.stop_reason
    walls = [float(r["wall_seconds"]) for r in rows(tmp_path / "r.db")]
    assert walls and sum(walls[:-1]) < 1.08 <= sum(walls)
    # stop_at one second from now: no trial (each lasts several seconds of tank time) fits.
    soon = (dt.datetime.now() + dt.timedelta(seconds=1)).isoformat(timespec="seconds")
    other = tmp_path / "later"
    other.mkdir()
    path = write_campaign(other)
    path.write_text(
        path.read_text().replace("budget: {max_trials: 6}", f'budget: {{stop_at: "{soon}"}}')
    )
    outcome = run_file(path, display=CampaignDisplay(stream=sink, live=False))
    sink.close()
    assert outcome.exit_code == 0 and "stop_at" in outcome.stop_reason
    assert rows(other / "r.db") == []


@pytest.mark.slow
def test_a_larger_budget_continues_with_extend(reference: Path, tmp_path: Path) -> None:
    import shutil

    from orchestrator.campaign.runner import run_file
    from orchestrator.console.display import CampaignDisplay
    from orchestrator.errors import UserInputError

    shutil.copy(reference, tmp_path / "r.db")  # a finished 6-trial campaign
    path = write_campaign(tmp_path, trials=7)
    sink = open(os.devnull, "w")  # noqa: SIM115 - closed below
    with pytest.raises(UserInputError, match=r"budget\.max_trials.*--extend"):
        run_file(path, resume=True, display=CampaignDisplay(stream=sink, live=False))
    outcome = run_file(path, resume=True, extend=True, display=CampaignDisplay(stream=sink))
    sink.close()
    assert outcome.exit_code == 0 and outcome.trials_run == 1
    assert [r["idx"] for r in rows(tmp_path / "r.db")] == list(range(7))
    # The first six are untouched.
    assert [[r[k] for k in COMPARED] for r in rows(tmp_path / "r.db")[:6]] == [
        [r[k] for k in COMPARED] for r in rows(reference)
    ]
