"""A campaign left alone overnight: the board replugged under another name, the computer
restarted by the service unit's own command (issue 29).

The truth each time is a campaign on the same board that nothing happened to: the twin's
trial k is a function of (seed, k), so a campaign that lost its port, or its process, and
went on must end with the very same settings, scores and proposals, its budget complete.
"""

from __future__ import annotations

import contextlib
import json
import os
import shlex
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from drivers.usb_port import BY_ID_ENV
from tests.testing.campaign import (
    COMPARED,
    decision,
    final_attempts,
    rows,
    wait_for,
    write_campaign,
)
from tests.testing.cli import command as command_of
from tests.testing.cli import env
from tests.testing.pty_device import UsbBoard

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="needs a Linux pty")
RECONNECT = {"timeouts": {"reconnect_attempts": 6, "reconnect_backoff_s": 0.25}}


def run_quietly(path: Path) -> int:
    from orchestrator.campaign.runner import run_file
    from orchestrator.console.display import CampaignDisplay

    with open(os.devnull, "w") as sink:
        return run_file(path, display=CampaignDisplay(stream=sink, live=False)).exit_code


def usb_campaign(folder: Path, board: UsbBoard, trials: int = 6) -> Path:
    return write_campaign(folder, trials=trials, rig={"port": board.port, **RECONNECT})


def same_campaign(db: Path, reference: Path) -> None:
    got, want = final_attempts(db), final_attempts(reference)
    assert [[r[k] for k in COMPARED] for r in got] == [[r[k] for k in COMPARED] for r in want]
    assert [decision(r) for r in got] == [decision(r) for r in want]
    assert {r["status"] for r in got} == {"completed"}


@pytest.fixture
def board(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):  # type: ignore[no-untyped-def]
    monkeypatch.setenv(BY_ID_ENV, str(tmp_path / "by-id"))
    usb = UsbBoard(tmp_path / "by-id", "TNK0042")
    usb.plug()
    yield usb
    usb.unplug()


@pytest.mark.slow
def test_a_replug_under_another_name_mid_campaign_loses_nothing(
    board: UsbBoard, tmp_path: Path
) -> None:
    (tmp_path / "ref").mkdir()
    reference = usb_campaign(tmp_path / "ref", board)
    assert run_quietly(reference) == 0
    db = tmp_path / "r.db"
    path = usb_campaign(tmp_path, board)

    def replug() -> None:  # while trial 3 streams: pulled, and back a moment later
        until(lambda: len(rows(db, "status = 'completed'")) >= 2)
        sent = board.frames_sent()
        until(lambda: board.frames_sent() > sent + 20)
        board.unplug()
        threading.Event().wait(0.4)
        board.plug()

    mover = threading.Thread(target=replug, daemon=True)
    mover.start()
    assert run_quietly(path) == 0
    mover.join(timeout=30)
    assert len(board.names) == 2 and board.names[0] != board.names[1]  # renamed by the replug
    same_campaign(db, tmp_path / "ref" / "r.db")
    for r in rows(db):  # a trial cut by the pull is interrupted, never failed
        assert r["status"] in ("completed", "interrupted"), r["reason"]


def until(predicate: Callable[[], bool], timeout_s: float = 120) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with contextlib.suppress(sqlite3.OperationalError):  # the database not there yet
            if predicate():
                return
        time.sleep(0.002)
    raise AssertionError("timed out waiting for the campaign")


def exec_start(unit: str) -> list[str]:
    """The unit's command as systemd runs it: its quoting undone, %% and $$ made single."""
    line = next(x for x in unit.splitlines() if x.startswith("ExecStart="))
    words = shlex.split(line.removeprefix("ExecStart="))
    return [w.replace("%%", "%").replace("$$", "$") for w in words]


@pytest.mark.slow
def test_the_service_command_starts_then_resumes_after_a_kill(tmp_path: Path) -> None:
    (tmp_path / "ref").mkdir()
    assert run_quietly(write_campaign(tmp_path / "ref", trials=6)) == 0
    path = write_campaign(tmp_path, trials=6)
    config_home = tmp_path / "config home"  # a space: the unit's quoting is exercised
    service_env = env() | {"XDG_CONFIG_HOME": str(config_home)}
    installed = subprocess.run(
        command_of("service", "install", str(path), "--json"),
        env=service_env,
        capture_output=True,
        text=True,
    )
    assert installed.returncode == 0, installed.stderr
    doc = json.loads(installed.stdout)
    unit_file = config_home / "systemd" / "user" / "tentacle-e2e.service"
    assert doc["unit"] == str(unit_file) and doc["written"]
    unit = unit_file.read_text()
    assert "RestartPreventExitStatus=2 3" in unit and "WantedBy=default.target" in unit
    command = exec_start(unit)
    assert command[-2:] == [str(path), "--resume-if-started"] and command == doc["exec_start"]

    db = tmp_path / "r.db"
    first = subprocess.Popen(
        command,
        cwd=tmp_path,
        env=env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    wait_for(lambda: len(rows(db, "status = 'completed'")) >= 2, first)  # type: ignore[arg-type]
    first.send_signal(signal.SIGKILL)  # the power cut: no handler runs
    first.wait(timeout=30)
    assert len(rows(db, "status = 'completed'")) < 6
    # After the reboot systemd runs the very same command: it resumes, to the budget.
    again = subprocess.run(command, cwd=tmp_path, env=env(), capture_output=True, text=True)
    assert again.returncode == 0, again.stderr[-3000:]
    same_campaign(db, tmp_path / "ref" / "r.db")
    # And once finished, a restart has nothing to do but say so (exit 2: no restart loop).
    done = subprocess.run(command, cwd=tmp_path, env=env(), capture_output=True, text=True)
    assert done.returncode in (0, 2), done.stderr[-2000:]


@pytest.mark.slow
def test_an_emergency_stop_is_waited_out_and_the_campaign_loses_nothing(tmp_path: Path) -> None:
    """The e-stop pressed 1.5 s into the streaming, held 2 s (the simulated firmware's
    input): the trial it cut is kept interrupted, the run waits for the release, and the
    campaign ends identical to one nobody stopped, the failure budget untouched."""
    (tmp_path / "ref").mkdir()
    assert run_quietly(write_campaign(tmp_path / "ref", trials=5)) == 0
    path = write_campaign(
        tmp_path,
        trials=5,
        query="&estop_after=1.5&estop_for=2",
        failure_budget={"max_consecutive": 2, "max_total": 1, "retries": 0},
    )
    assert run_quietly(path) == 0
    db = tmp_path / "r.db"
    cut = rows(db, "status = 'interrupted'")
    assert len(cut) == 1 and "emergency stop" in str(cut[0]["reason"]), cut
    same_campaign(db, tmp_path / "ref" / "r.db")
    log = (tmp_path / "r.log").read_text()
    assert "emergency stop released" in log
