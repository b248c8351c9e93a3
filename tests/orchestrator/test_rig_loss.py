"""A rig that is not there, or goes away, is not the setting's fault (issue 14).

On the simulated rig a port can vanish after a chosen number of stream seconds, for good or
for a while (``disconnect_after``, ``reconnect_after``). The independent truth is a campaign
with the same seed that never lost its rig: the twin's trial k is a function of (seed, k), so
a campaign that loses its rig and picks up again must end with the very same settings,
scores and proposal details, and must not have spent a retry or its failure budget on it.
"""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
from pathlib import Path

import pytest

from orchestrator.campaign.runner import run_file
from orchestrator.console.display import CampaignDisplay
from orchestrator.errors import RunFailed, UserInputError
from tests.testing.campaign import COMPARED, campaign_yaml, decision, final_attempts, rows
from tests.testing.cli import finished, tentacle

SIM = "sim://dragonskin?seed=3"
LOST_AT = 2  # the slot whose trial loses the rig (the last of the initial design)


def write(folder: Path, port: str) -> Path:
    path = folder / "lost.yaml"
    text = campaign_yaml(
        name="lost",
        rig={"port": port, "timeouts": {"reconnect_attempts": 2, "reconnect_backoff_s": 0.25}},
        objective=None,
        budget={"max_trials": 5},
        # retries 0 and max_total 1: a single attempt counted as failed would give the
        # setting up and stop the run, so the comparison sees any rig loss charged to it.
        failure_budget={"max_consecutive": 2, "max_total": 1, "retries": 0},
        database=f"sqlite:///{folder / 'r.db'}",
    )
    path.write_text(text, encoding="utf-8")
    return path


def run(path: Path, **kwargs: bool) -> object:
    with open(os.devnull, "w") as sink:
        return run_file(path, display=CampaignDisplay(stream=sink, live=False), **kwargs)


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("uninterrupted")
    outcome = run(write(folder, SIM))
    assert outcome.exit_code == 0, outcome.stop_reason
    return folder / "r.db"


def mid_trial(reference: Path, index: int) -> float:
    """Stream seconds half-way into trial ``index`` (each plays 1 + 5 cycles; tares stream
    nothing), from the settings the uninterrupted campaign played."""
    f = [float(r["frequency_hz"]) for r in final_attempts(reference)]
    return sum(6 / x for x in f[:index]) + 0.5 * 6 / f[index]


def assert_same_campaign(db: Path, reference: Path) -> None:
    got, want = final_attempts(db), final_attempts(reference)
    assert [[r[k] for k in COMPARED] for r in got] == [[r[k] for k in COMPARED] for r in want]
    assert [decision(r) for r in got] == [decision(r) for r in want]
    assert rows(db, "status = 'failed'") == []  # no retry, no failure budget spent


@pytest.mark.slow
def test_rig_lost_for_good_stops_the_run_and_resume_proposes_as_if_never_lost(
    reference: Path, tmp_path: Path
) -> None:
    path = write(tmp_path, f"{SIM}&disconnect_after={mid_trial(reference, LOST_AT):.4f}")
    with pytest.raises(RunFailed, match="did not come back") as stop:
        run(path)
    assert "tentacle resume lost" in str(stop.value)  # says what to do
    attempts = rows(tmp_path / "r.db")
    assert [r["status"] for r in attempts] == ["completed"] * LOST_AT + ["interrupted"]
    assert "rig lost: PortLostError" in str(attempts[-1]["reason"])
    # The cable is fixed (here: the port no longer vanishes); the campaign goes on.
    write(tmp_path, SIM)
    outcome = run(path, resume=True, extend=True)
    assert outcome.exit_code == 0, outcome.stop_reason
    slot = rows(tmp_path / "r.db", f'"index" = {LOST_AT}')
    assert [r["status"] for r in slot] == ["interrupted", "completed"]
    assert_same_campaign(tmp_path / "r.db", reference)


@pytest.mark.slow
def test_a_port_that_comes_back_mid_trial_costs_the_setting_nothing(
    reference: Path, tmp_path: Path
) -> None:
    at = mid_trial(reference, LOST_AT)
    # Gone for 0.1 s: within the driver's reconnect budget (2 x 0.25 s), so the run goes on.
    outcome = run(write(tmp_path, f"{SIM}&disconnect_after={at:.4f}&reconnect_after=0.1"))
    assert outcome.exit_code == 0, outcome.stop_reason
    slot = rows(tmp_path / "r.db", f'"index" = {LOST_AT}')
    assert [r["status"] for r in slot] == ["interrupted", "completed"]
    assert "rig lost" in str(slot[0]["reason"]) and slot[0]["reconnects"] == 1
    assert_same_campaign(tmp_path / "r.db", reference)


def test_a_rig_that_cannot_be_opened_is_bad_input_and_nothing_is_stored(
    tmp_path: Path, reference: Path
) -> None:
    port = tmp_path / "ttyUSB9"  # no such device
    path = write(tmp_path, str(port))
    rc, out, err = finished(tentacle("run", str(path), cwd=tmp_path), timeout=120)
    assert rc == 2 and out == "", err[-3000:]
    text = " ".join(err.split())
    assert "lost.yaml:4: rig.port: cannot open the rig" in text and "Traceback" not in text
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lost.yaml"]  # no database, no log
    # `check` (without --rig, it talks to nothing) warns that the device is not there.
    rc, out, err = finished(tentacle("check", str(path), "--json", cwd=tmp_path), timeout=120)
    assert rc == 0 and json.loads(out)["port_present"] is False, err[-3000:]
    rc, _, err = finished(tentacle("check", str(path), cwd=tmp_path), timeout=120)
    assert rc == 0 and "does not exist on this machine" in " ".join(err.split())
    # Resuming a stored campaign with a wrong port changes nothing in it either.
    shutil.copy(reference, tmp_path / "r.db")
    before = rows(tmp_path / "r.db")
    with pytest.raises(UserInputError, match=r"rig\.port: cannot open the rig"):
        run(path, resume=True, extend=True)
    assert rows(tmp_path / "r.db") == before
    con = sqlite3.connect(f"file:{tmp_path / 'r.db'}?mode=ro", uri=True)
    assert con.execute("SELECT status FROM campaigns").fetchone() == ("completed",)
    con.close()


def test_a_worker_that_loses_its_rig_says_how_to_rejoin_not_resume(tmp_path: Path) -> None:
    """A worker is not resumed (``tentacle resume`` is the single-rig runner): its hints say
    to start the same worker again, and its trial is left for any worker to re-run."""
    path = write(tmp_path, f"{SIM}&disconnect_after=1.0")
    text = path.read_text(encoding="utf-8").replace(
        "budget: {max_trials: 5}", "budget: {max_trials: 5, max_concurrent: 2}"
    )
    path.write_text(text, encoding="utf-8")
    rc, _out, err = finished(tentacle("run", str(path), "--worker", "w1", cwd=tmp_path))
    assert rc == 1, err[-3000:]
    flat = " ".join(err.split())
    assert "did not come back" in flat and "Traceback" not in err
    assert "tentacle resume" not in flat
    assert "reconnect the rig, then rejoin: tentacle run" in flat and "--worker w1" in flat
    attempts = rows(tmp_path / "r.db")
    assert [r["status"] for r in attempts] == ["interrupted"]  # re-run by the next claim


def test_a_worker_stopped_by_ctrl_c_says_how_to_rejoin(tmp_path: Path) -> None:
    import signal
    import time

    path = write(tmp_path, f"{SIM}&realtime=1")
    text = path.read_text(encoding="utf-8").replace(
        "budget: {max_trials: 5}", "budget: {max_trials: 5, max_concurrent: 2}"
    )
    path.write_text(text, encoding="utf-8")
    proc = tentacle("run", str(path), "--worker", "w1", cwd=tmp_path)
    log = tmp_path / "r.log"  # beside the database
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and "started" not in (
        log.read_text(encoding="utf-8") if log.exists() else ""
    ):
        time.sleep(0.1)
    proc.send_signal(signal.SIGINT)  # once: the trial finishes, then the worker stops
    rc, _out, err = finished(proc)
    assert rc == 130, err[-3000:]
    flat = " ".join(err.split())
    assert "rejoin with: tentacle run" in flat and "--worker w1" in flat
    assert "tentacle resume" not in flat
