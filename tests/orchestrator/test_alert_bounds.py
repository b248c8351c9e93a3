"""Alerts are bounded in total time: a target that trickles one byte a second (a real TCP
server on 127.0.0.1) never keeps a campaign, its lease or the dashboard's alert thread.

A socket timeout restarts on every byte received, so only a total deadline ends such a
delivery; these tests run the real `tentacle run` / `tentacle serve` subprocesses against
it, for each kind of alert target (webhook and SMTP e-mail). SIGTERM during such a
delivery: test_sigterm_states.py."""

from __future__ import annotations

import signal
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from orchestrator.store import Store
from tests.dashboard_helpers import run_tentacle, serving, write_campaign
from tests.orchestrator.test_alerts import Hooks


class Trickler:
    """Accepts connections and answers each with one byte per second, for ever: an HTTP
    status line or an SMTP greeting that never ends."""

    def __init__(self) -> None:
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = int(self.server.getsockname()[1])
        self.connections = 0
        self._stop = threading.Event()
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self.server.accept()
            except OSError:
                return
            self.connections += 1
            threading.Thread(target=self._trickle, args=(conn,), daemon=True).start()

    def _trickle(self, conn: socket.socket) -> None:
        with conn:
            while not self._stop.wait(1.0):
                try:
                    conn.sendall(b"2")  # "2..." is how both a 200 and a 220 begin
                except OSError:
                    return

    def close(self) -> None:
        self._stop.set()
        self.server.close()


@pytest.fixture
def trickler() -> Iterator[Trickler]:
    t = Trickler()
    yield t
    t.close()


def stuck_alerts(kind: str, port: int, timeout_s: float) -> str:
    target = (
        f"  webhook: [http://127.0.0.1:{port}/hook]\n"
        if kind == "webhook"
        else f"  email: {{to: [night@lab.example], smtp_host: 127.0.0.1, smtp_port: {port}}}\n"
    )
    return f"alerts:\n{target}  timeout_s: {timeout_s}\n"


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
