"""Alerts when a night goes wrong (or right): completed, failed, stalled, stop_at reached.

Two senders, both optional: a webhook POST of Slack-compatible JSON (``{"text": ...}``,
which Slack, Mattermost, Rocket.Chat and Teams' incoming webhooks accept) and an e-mail over
SMTP. Two places raise them:

- the campaign itself, from the ``alerts:`` key of its file: the runner calls
  :func:`notify_end` when the campaign ends, and a :class:`StallWatch` thread alerts when no
  trial has been committed for ``stalled_after_minutes`` (a hung rig, a stuck estimator);
- ``tentacle serve --alert-webhook/--alert-email``: a :class:`DatabaseWatcher` reads the
  database and alerts on every campaign's end and on stalls, including a runner that died
  and so cannot alert itself.

An alert that cannot be delivered (target down, DNS, refused) is logged and dropped: it
never raises into the campaign. Delivery is bounded in *total* time, not per read (a socket
timeout restarts on every byte, so a target that trickles one byte a second would defeat
it): each target gets ``timeout_s`` from connect to last byte, then it is abandoned (its
daemon thread is left to die with the process). Alerts never wait on the campaign's path:
they go into a small queue (:class:`Outbox`) that a daemon thread drains, and at exit the
program waits at most ``timeout_s`` for what is still queued, after the lease is released.
"""

from __future__ import annotations

import datetime as dt
import functools
import json
import logging
import os
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from orchestrator.trial_state import CampaignStatus

# A child of the campaign logger: alert troubles land in the campaign's log file.
log = logging.getLogger("tentacle.campaign.alerts")

Event = Literal["completed", "failed", "stalled", "stop_at", "approval", "estop"]
EVENTS: tuple[Event, ...] = ("completed", "failed", "stalled", "stop_at", "approval", "estop")


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, strict=True)


class EmailConfig(_Model):
    to: list[str] = Field(min_length=1)
    sender: str = "tentacle@localhost"
    smtp_host: str = "localhost"
    smtp_port: int = Field(25, ge=1, le=65535)
    starttls: bool = False
    username: str | None = None
    # The password is never written in the campaign file: name the variable that holds it.
    password_env: str | None = None


class AlertsConfig(_Model):
    # Not "on": YAML 1.1 reads an unquoted on as the boolean true.
    events: list[Event] = Field(default_factory=lambda: list(EVENTS))
    webhook: list[str] = Field(default_factory=list)
    email: EmailConfig | None = None
    stalled_after_minutes: float = Field(30.0, gt=0, le=7 * 24 * 60)
    timeout_s: float = Field(10.0, gt=0, le=120)

    @field_validator("webhook")
    @classmethod
    def _http_urls(cls, urls: list[str]) -> list[str]:
        for url in urls:
            if not url.startswith(("http://", "https://")):
                raise ValueError(f"expected an http:// or https:// URL, got {url!r}")
        return urls


@dataclass(frozen=True)
class Alert:
    event: Event
    campaign: str
    message: str

    @property
    def text(self) -> str:
        return f"tentacle: campaign {self.campaign} {self.event}: {self.message}"


def parse_smtp(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":") if ":" in text else (text, "", "25")
    if not host or not port.isdigit():
        raise ValueError(f"--smtp: expected HOST[:PORT], got {text!r}")
    return host, int(port)


def event_of(status: str, reason: str | None) -> Event | None:
    """The alert a campaign's final status means (none for a Ctrl-C stop)."""
    if status == CampaignStatus.FAILED:
        return "failed"
    if status == CampaignStatus.COMPLETED:
        return "stop_at" if (reason or "").startswith("stop_at") else "completed"
    return None


# ------------------------------------------------------------------ sending


def _post_webhook(url: str, alert: Alert, timeout_s: float) -> None:
    import urllib.request

    body = json.dumps({"text": alert.text, "event": alert.event, "campaign": alert.campaign})
    request = urllib.request.Request(
        url, data=body.encode(), headers={"Content-Type": "application/json"}, method="POST"
    )
    with urllib.request.urlopen(request, timeout=timeout_s) as response:
        response.read()


def _send_email(cfg: EmailConfig, alert: Alert, timeout_s: float) -> None:
    import smtplib
    from email.message import EmailMessage

    msg = EmailMessage()
    msg["Subject"] = f"[tentacle] {alert.campaign}: {alert.event}"
    msg["From"] = cfg.sender
    msg["To"] = ", ".join(cfg.to)
    msg.set_content(alert.text + "\n")
    with smtplib.SMTP(cfg.smtp_host, cfg.smtp_port, timeout=timeout_s) as smtp:
        if cfg.starttls:
            smtp.starttls()
        if cfg.username:
            smtp.login(cfg.username, os.environ.get(cfg.password_env or "", ""))
        smtp.send_message(msg)


class DeliveryTimeout(Exception):
    """A target did not finish within its total time (``timeout_s``); it was abandoned."""


def within(deliver: Callable[[], None], total_s: float) -> None:
    """``deliver()`` given at most ``total_s`` in all, else :class:`DeliveryTimeout`.

    It runs on a daemon thread that is abandoned past the deadline: urllib and smtplib only
    time out per read, and a daemon thread never keeps the process alive.
    """
    failure: list[BaseException] = []

    def attempt() -> None:
        try:
            deliver()
        except BaseException as exc:  # handed to the caller's thread
            failure.append(exc)

    thread = threading.Thread(target=attempt, name="tentacle-alert-delivery", daemon=True)
    thread.start()
    thread.join(total_s)
    if thread.is_alive():
        raise DeliveryTimeout(f"no answer within timeout_s={total_s:g} s in all; abandoned")
    if failure:
        raise failure[0]


def send(config: AlertsConfig, alert: Alert) -> list[str]:
    """Deliver to every target, each within ``timeout_s`` in all; the failures as messages
    (logged, never raised). Blocking: the campaign and the dashboard post to an
    :class:`Outbox` instead."""
    if alert.event not in config.events:
        return []
    problems: list[str] = []
    targets: list[tuple[str, Callable[[], None]]] = [
        (f"webhook {url}", functools.partial(_post_webhook, url, alert, config.timeout_s))
        for url in config.webhook
    ]
    if config.email is not None:
        email = config.email
        targets.append(
            (
                f"e-mail via {email.smtp_host}:{email.smtp_port}",
                lambda: _send_email(email, alert, config.timeout_s),
            )
        )
    for name, deliver in targets:
        try:
            within(deliver, config.timeout_s)
            log.info("alert %s sent to %s", alert.event, name)
        except Exception as exc:  # any failure of a target: logged, the campaign goes on
            problems.append(f"{name}: {type(exc).__name__}: {exc}")
            log.warning("alert %s not delivered to %s: %s", alert.event, name, exc)
    return problems


class Outbox:
    """Alerts off the caller's path: a bounded queue drained by one daemon thread.

    ``post`` never blocks (a full queue drops the alert, with a warning); ``drain`` waits at
    most its bound for what is queued and returns anyway, and the daemon thread never keeps
    the process alive.
    """

    def __init__(self, size: int = 16) -> None:
        self._queue: queue.Queue[tuple[AlertsConfig, Alert]] = queue.Queue(maxsize=size)
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()

    def post(self, config: AlertsConfig, alert: Alert) -> None:
        if alert.event not in config.events:
            return
        with self._lock:
            if self._thread is None:
                self._thread = threading.Thread(
                    target=self._drain_forever, name="tentacle-alert-outbox", daemon=True
                )
                self._thread.start()
        try:
            self._queue.put_nowait((config, alert))
        except queue.Full:
            log.warning(
                "alert %s for %s dropped: too many alerts queued", alert.event, alert.campaign
            )

    def drain(self, wait_s: float) -> bool:
        """Wait at most ``wait_s`` for the queued alerts; whether all were handled."""
        deadline = time.monotonic() + wait_s
        with self._queue.all_tasks_done:
            while self._queue.unfinished_tasks:
                left = deadline - time.monotonic()
                if left <= 0:
                    log.warning(
                        "%d alert(s) still being delivered after %g s: not waiting longer",
                        self._queue.unfinished_tasks,
                        wait_s,
                    )
                    return False
                self._queue.all_tasks_done.wait(left)
        return True

    def _drain_forever(self) -> None:
        while True:
            config, alert = self._queue.get()
            try:
                send(config, alert)
            except Exception:  # a bug here must not end the outbox
                log.exception("alert %s for %s failed", alert.event, alert.campaign)
            finally:
                self._queue.task_done()


# The process's outbox: the campaign's alerts (end, stall) and the dashboard's go through it.
OUTBOX = Outbox()


def notify_end(config: AlertsConfig | None, campaign: str, status: str, reason: str) -> None:
    """The runner's end-of-campaign hook: queue the alert if the campaign file asks for it
    (delivered off the campaign's path; :func:`drain_at_exit` waits for it, bounded)."""
    event = event_of(status, reason)
    if config is None or event is None:
        return
    OUTBOX.post(config, Alert(event, campaign, reason))


# How much longer than a delivery's own bound the exit waits: the outbox's thread may begin
# a delivery (and its clock) a little after the exit's wait began, on a loaded machine, and a
# delivery that runs out of time should still say so in the log before the process ends.
DRAIN_GRACE_S = 1.0


def drain_at_exit(config: AlertsConfig | None) -> None:
    """At the program's end: give the queued alerts at most ``timeout_s`` (and
    ``DRAIN_GRACE_S``) in all."""
    if config is not None:
        OUTBOX.drain(config.timeout_s + DRAIN_GRACE_S)


# ------------------------------------------------------------------ watching


class StallWatch:
    """Inside the runner: alert once when ``progress()`` has not changed for the stall time."""

    def __init__(self, config: AlertsConfig, campaign: str, progress: Callable[[], int]) -> None:
        self.config = config
        self.campaign = campaign
        self.progress = progress
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="tentacle-stall-watch", daemon=True)

    def start(self) -> StallWatch:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)

    def _run(self) -> None:
        limit = self.config.stalled_after_minutes * 60.0
        last, since, alerted = self.progress(), time.monotonic(), False
        while not self._stop.wait(min(30.0, limit / 4)):
            now_count = self.progress()
            if now_count != last:
                last, since, alerted = now_count, time.monotonic(), False
            elif not alerted and time.monotonic() - since >= limit:
                minutes = (time.monotonic() - since) / 60
                OUTBOX.post(self.config, Alert("stalled", self.campaign, _stall_text(minutes)))
                alerted = True


def notify(config: AlertsConfig | None, event: Event, campaign: str, message: str) -> None:
    """Something a person must act on (a proposal waiting for ``tentacle approve``, the
    emergency stop pressed): queue the alert if the campaign file asks for the event
    (delivered off the campaign's path, like the others)."""
    if config is None or event not in config.events:
        return
    OUTBOX.post(config, Alert(event, campaign, message))


def start_stall_watch(
    config: AlertsConfig | None, campaign: str, progress: Callable[[], int]
) -> StallWatch | None:
    if config is None or "stalled" not in config.events:
        return None
    return StallWatch(config, campaign, progress).start()


def _stall_text(minutes: float) -> str:
    return f"no trial committed for {minutes:.1f} minutes"


class DatabaseWatcher:
    """For ``tentacle serve``: alerts from what the (read-only) database shows, every poll."""

    def __init__(self, database: Any, config: AlertsConfig, poll_s: float | None = None) -> None:
        self.database = database
        self.config = config
        self.limit_s = config.stalled_after_minutes * 60.0
        self.poll_s = poll_s if poll_s is not None else min(15.0, self.limit_s / 4)
        self._status: dict[str, str] | None = None  # None until the first look
        self._stalled: set[tuple[str, str]] = set()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="tentacle-alerts", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)

    def _run(self) -> None:
        while True:
            try:
                self.check(dt.datetime.now(dt.UTC).replace(tzinfo=None))
            except Exception:  # a database hiccup must not end the watch
                log.exception("alert watch: reading the database failed")
            if self._stop.wait(self.poll_s):
                return

    def check(self, now: dt.datetime) -> list[Alert]:
        """One look at the database; the alerts it raised."""
        store = self.database.store
        raised: list[Alert] = []
        seen: dict[str, str] = {}
        for summary in store.campaign_summaries():
            c = summary["campaign"]
            seen[c.name] = c.status
            before = None if self._status is None else self._status.get(c.name)
            event = event_of(c.status, c.status_reason)
            if before is not None and before != c.status and event is not None:
                raised.append(Alert(event, c.name, c.status_reason or c.status))
            if c.status == CampaignStatus.RUNNING:
                last = _last_commit(self.database, c)
                if (now - last).total_seconds() >= self.limit_s:
                    key = (c.name, str(last))
                    if key not in self._stalled:
                        self._stalled.add(key)
                        minutes = (now - last).total_seconds() / 60
                        raised.append(Alert("stalled", c.name, _stall_text(minutes)))
        self._status = seen
        for alert in raised:
            OUTBOX.post(self.config, alert)  # the next look is not held up by a slow target
        return raised


def _last_commit(database: Any, campaign: Any) -> dt.datetime:
    trials = database.trials(campaign.id)
    finished = [t.finished_at for t in trials if t.finished_at is not None]
    return max([campaign.updated_at, *finished])
