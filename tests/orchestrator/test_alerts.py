"""Alerts, delivered to real local servers: an HTTP server (Python's http.server) for the
webhook and an SMTP server (aiosmtpd) for e-mail. Campaigns run as `tentacle run`
subprocesses on the simulated rig; `tentacle serve` watches a database for stalls."""

from __future__ import annotations

import datetime as dt
import socket
import time
from collections.abc import Iterator
from email import message_from_bytes
from pathlib import Path
from typing import Any

import pytest

from orchestrator.alerts import AlertsConfig, StallWatch
from orchestrator.store import Store
from tests.testing.alert_targets import Hooks
from tests.testing.cli import run_tentacle
from tests.testing.dashboard import free_port, serving, write_campaign


@pytest.fixture
def hooks() -> Iterator[Hooks]:
    h = Hooks()
    yield h
    h.server.shutdown()
    h.server.server_close()


@pytest.fixture
def smtp() -> Iterator[tuple[int, list[Any]]]:
    from aiosmtpd.controller import Controller

    messages: list[Any] = []

    class Handler:
        async def handle_DATA(self, server: Any, session: Any, envelope: Any) -> str:
            messages.append((envelope.rcpt_tos, message_from_bytes(envelope.content)))
            return "250 OK"

    port = free_port()
    controller = Controller(Handler(), hostname="127.0.0.1", port=port)
    controller.start()
    yield port, messages
    controller.stop()


def closed_port() -> int:
    """A local port nothing listens on (connections are refused at once)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def alerts_yaml(webhook: str, smtp_port: int, minutes: float = 30) -> str:
    return (
        "alerts:\n"
        f"  webhook: [{webhook}]\n"
        f"  email: {{to: [night@lab.example], smtp_host: 127.0.0.1, smtp_port: {smtp_port}}}\n"
        f"  stalled_after_minutes: {minutes}\n"
        "  timeout_s: 5\n"
    )


def test_a_completed_campaign_posts_and_mails(tmp_path: Path, hooks: Hooks, smtp: Any) -> None:
    port, mails = smtp
    path = write_campaign(tmp_path, trials=2, extra=alerts_yaml(hooks.url, port))
    done = run_tentacle("run", str(path), cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    posts = hooks.wait(1)
    assert len(posts) == 1
    assert posts[0]["path"] == "/hook" and posts[0]["type"] == "application/json"
    body = posts[0]["json"]
    assert body["event"] == "completed" and body["campaign"] == "web"
    assert "budget reached: 2 trials" in body["text"]  # Slack shows the "text" field
    assert len(mails) == 1
    rcpt, msg = mails[0]
    assert rcpt == ["night@lab.example"]
    assert msg["Subject"] == "[tentacle] web: completed"
    assert "budget reached" in msg.get_payload()


def test_a_failed_campaign_alerts_failed(tmp_path: Path, hooks: Hooks, smtp: Any) -> None:
    port, mails = smtp
    extra = alerts_yaml(hooks.url, port) + "failure_budget: {max_consecutive: 1, retries: 0}\n"
    # 30% of the frames dropped: every recording is invalid, the first failure ends the run.
    path = write_campaign(tmp_path, trials=3, extra=extra, query="&drop=0.3")
    done = run_tentacle("run", str(path), cwd=tmp_path)
    assert done.returncode == 1, done.stderr[-2000:]
    assert [p["json"]["event"] for p in hooks.wait(1)] == ["failed"]
    assert "failed in a row" in hooks.posts[0]["json"]["text"]
    assert mails[0][1]["Subject"] == "[tentacle] web: failed"


def test_stop_at_reached_alerts_stop_at(tmp_path: Path, hooks: Hooks, smtp: Any) -> None:
    port, _ = smtp
    past = (dt.datetime.now() - dt.timedelta(hours=1)).strftime("%Y-%m-%dT%H:%M")
    text = write_campaign(tmp_path, trials=5).read_text()
    text = text.replace("budget: {max_trials: 5}", f'budget: {{max_trials: 5, stop_at: "{past}"}}')
    path = tmp_path / "stop.yaml"
    path.write_text(text + alerts_yaml(hooks.url, port))
    done = run_tentacle("run", str(path), cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    assert [p["json"]["event"] for p in hooks.wait(1)] == ["stop_at"]


def test_unreachable_targets_are_logged_and_the_campaign_goes_on(tmp_path: Path) -> None:
    dead = closed_port()
    extra = alerts_yaml(f"http://127.0.0.1:{dead}/hook", dead)
    path = write_campaign(tmp_path, trials=2, extra=extra)
    done = run_tentacle("run", str(path), cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    log = (tmp_path / "r.log").read_text()
    assert "campaign completed" in log
    assert "not delivered to webhook" in log and "not delivered to e-mail" in log


def test_the_runner_stall_watch_alerts_once_per_stall(hooks: Hooks) -> None:
    config = AlertsConfig.model_validate({"webhook": [hooks.url], "stalled_after_minutes": 0.01})
    count = [0]
    watch = StallWatch(config, "night", lambda: count[0]).start()
    try:
        assert [p["json"]["event"] for p in hooks.wait(1, timeout=20)] == ["stalled"]
        time.sleep(1.5)  # still stuck: no second alert for the same stall
        assert len(hooks.posts) == 1
        count[0] += 1  # a trial came; the next stall alerts again
        hooks.wait(2, timeout=20)
        assert len(hooks.posts) == 2
    finally:
        watch.stop()


def test_serve_alerts_when_a_running_campaign_stops_committing(
    tmp_path: Path, hooks: Hooks
) -> None:
    db = tmp_path / "stuck.db"
    with Store.open(f"sqlite:///{db}") as store:
        c = store.create_campaign("stuck", "name: stuck", "0" * 64, "test")
        store.set_campaign_status(c.id, "running")  # as a runner that then died would leave it
    args = ("--alert-webhook", hooks.url, "--stalled-minutes", "0.02")
    with serving(db, *args) as srv:
        posts = hooks.wait(1, timeout=60)
        assert srv.proc.poll() is None
    assert [(p["json"]["event"], p["json"]["campaign"]) for p in posts] == [("stalled", "stuck")]
    assert "no trial committed for" in posts[0]["json"]["text"]


def test_the_alerts_key_is_checked_and_leaves_the_config_hash_alone(tmp_path: Path) -> None:
    from orchestrator.config import config_hash, parse_campaign
    from orchestrator.errors import UserInputError

    text = write_campaign(tmp_path).read_text()
    plain = parse_campaign(text, "c.yaml")
    alerted = parse_campaign(text + alerts_yaml("http://127.0.0.1:9/hook", 2525), "c.yaml")
    assert alerted.alerts is not None and alerted.alerts.webhook == ["http://127.0.0.1:9/hook"]
    assert alerted.alerts.email is not None and alerted.alerts.email.smtp_port == 2525
    assert plain.alerts is None
    # Who gets told changes nothing a trial means: same hash, so a resume may add alerts.
    assert config_hash(plain) == config_hash(alerted)
    with pytest.raises(UserInputError) as bad:
        parse_campaign(text + "alerts:\n  webhook: [ftp://lab/hook]\n", "c.yaml")
    assert "alerts.webhook" in str(bad.value) and "http" in str(bad.value)
    with pytest.raises(UserInputError) as unknown:
        parse_campaign(text + "alerts:\n  events: [finished]\n", "c.yaml")
    assert "alerts.events" in str(unknown.value) and "completed" in str(unknown.value)
