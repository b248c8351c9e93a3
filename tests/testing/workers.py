"""Campaign workers as real ``tentacle run --worker`` subprocesses on one shared campaign,
and their trials read back from the database itself (psycopg or sqlite3, no Store)."""

from __future__ import annotations

import sqlite3
import subprocess
import time
from pathlib import Path
from typing import Any

from tests.testing.campaign import campaign_yaml
from tests.testing.cli import tentacle
from tests.testing.postgres import PostgresServer

SIM = "sim://dragonskin?seed=3&realtime=1"

QUERY = (
    'SELECT t.id, t."index", t.attempt, t.status, l.worker FROM trials t '
    'LEFT JOIN trial_leases l ON l.trial_id = t.id ORDER BY t."index", t.attempt'
)


def write(folder: Path, *, trials: int, cycles: int, port: str = SIM, read_s: float = 0.5) -> Path:
    """``folder/shared.yaml``: the default campaign on ``port``, three trials at a time."""
    path = folder / "shared.yaml"
    text = campaign_yaml(
        name="shared",
        rig={"port": port, "timeouts": {"read_s": read_s}},
        protocol={"measured_cycles": cycles},
        budget={"max_trials": trials, "max_concurrent": 3},
        database=f"sqlite:///{folder}/r.db",
    )
    path.write_text(text)
    return path


class Rows:
    """The trials as the database itself returns them (psycopg or sqlite3, no Store)."""

    def __init__(self, server: PostgresServer | None, url: str, folder: Path) -> None:
        self.server, self.url, self.folder = server, url, folder

    def __call__(self, sql: str = QUERY) -> list[tuple[Any, ...]]:
        if self.server is None:
            try:
                con = sqlite3.connect(f"file:{self.folder / 'r.db'}?mode=ro", uri=True, timeout=30)
                try:
                    return [tuple(r) for r in con.execute(sql)]
                finally:
                    con.close()
            except sqlite3.OperationalError:
                return []  # not created yet
        with self.server.connect(self.url.rsplit("/", 1)[1]) as con:  # type: ignore[attr-defined]
            try:
                return [tuple(r) for r in con.execute(sql).fetchall()]
            except Exception:
                return []  # the tables are not created yet


def wait_until(check: Any, procs: list[subprocess.Popen[str]], timeout: float = 150) -> Any:
    """Polls ``check`` until it returns something true; fails if a worker ends badly first."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        got = check()
        if got:
            return got
        for p in procs:
            if p.poll() is not None and p.returncode != 0:
                err = p.stderr.read() if p.stderr else ""
                raise AssertionError(f"a worker ended early ({p.returncode}): {err[-3000:]}")
        time.sleep(0.05)
    raise AssertionError("timed out")


def worker(path: Path, name: str, db: str, cwd: Path) -> subprocess.Popen[str]:
    """``tentacle run PATH --worker NAME --db DB``, started."""
    return tentacle("run", str(path), "--worker", name, "--db", db, cwd=cwd)
