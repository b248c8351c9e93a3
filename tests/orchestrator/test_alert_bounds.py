"""Alerts are bounded in total time: a target that trickles one byte a second (a real TCP
server on 127.0.0.1) never keeps a campaign, its lease or the dashboard's alert thread.

A socket timeout restarts on every byte received, so only a total deadline ends such a
delivery; these tests run the real `tentacle run` / `tentacle serve` subprocesses against
it, for each kind of alert target (webhook and SMTP e-mail). SIGTERM during such a
delivery: test_sigterm_states.py."""

from __future__ import annotations

import signal
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from orchestrator.store import Store
from tests.testing.alert_targets import Hooks, Trickler, stuck_alerts
from tests.testing.cli import run_tentacle
from tests.testing.dashboard import serving, write_campaign


@pytest.fixture
def trickler() -> Iterator[Trickler]:
    t = Trickler()
    yield t
    t.close()


@pytest.mark.parametrize("kind", ["webhook", "email"])
def test_a_trickling_target_neither_holds_the_process_nor_its_lease(
    tmp_path: Path, trickler: Trickler, kind: str
) -> None:
    path = write_campaign(tmp_path, trials=2, extra=stuck_alerts(kind, trickler.port, 2))
    started = time.monotonic()
    done = run_tentacle("run", str(path), cwd=tmp_path, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert trickler.connections >= 1  # the alert did go out, to the stuck target
    log = (tmp_path / "r.log").read_text()
    assert "campaign completed" in log
    assert "not delivered" in log and "timeout_s=2 s in all" in log
    # The lease was let go: an extended resume is accepted at once (not refused as held).
    bigger = path.read_text().replace("max_trials: 2", "max_trials: 3")
    path.write_text(bigger)
    again = run_tentacle("run", str(path), "--resume", "--extend", cwd=tmp_path, timeout=120)
    assert again.returncode == 0, again.stderr[-2000:]
    assert time.monotonic() - started < 110


def test_the_dashboards_alerts_get_past_a_trickling_target(
    tmp_path: Path, trickler: Trickler
) -> None:
    hooks = Hooks()
    try:
        db = tmp_path / "stuck.db"
        with Store.open(f"sqlite:///{db}") as store:
            c = store.create_campaign("stuck", "name: stuck", "0" * 64, "test")
            store.set_campaign_status(c.id, "running")  # a runner that died would leave this
        stuck = f"http://127.0.0.1:{trickler.port}/hook"
        args = ("--alert-webhook", stuck, "--alert-webhook", hooks.url, "--stalled-minutes", "0.02")
        with serving(db, *args) as srv:
            # The stuck target is tried first; the next one still hears within the bound
            # (timeout_s, 10 s, for the stuck one), and the dashboard keeps serving.
            posts = hooks.wait(1, timeout=60)
            assert [p["json"]["event"] for p in posts] == ["stalled"]
            assert srv.get("/")[0] in (200, 302, 401)
            srv.proc.send_signal(signal.SIGTERM)
            srv.proc.wait(timeout=20)
    finally:
        hooks.server.shutdown()
        hooks.server.server_close()
