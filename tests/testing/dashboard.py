"""Helpers for the dashboard tests: a real `tentacle serve` subprocess on a free local port,
plain-stdlib HTTP requests to it, and short campaigns run as `tentacle run` subprocesses."""

from __future__ import annotations

import http.client
import json
import re
import socket
import subprocess
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tests.testing import campaign
from tests.testing.cli import tentacle


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Served:
    proc: subprocess.Popen[str]
    port: int
    banner: str

    @property
    def base(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def get(
        self, path: str, headers: dict[str, str] | None = None, method: str = "GET"
    ) -> tuple[int, dict[str, str], bytes]:
        conn = http.client.HTTPConnection("127.0.0.1", self.port, timeout=120)
        try:
            conn.request(method, path, headers=headers or {})
            response = conn.getresponse()
            return response.status, dict(response.getheaders()), response.read()
        finally:
            conn.close()

    def json(self, path: str, headers: dict[str, str] | None = None) -> Any:
        status, _, body = self.get(path, headers)
        assert status == 200, (path, status, body[:500])
        return json.loads(body)


@contextmanager
def serving(db: Path | str, *args: str, timeout: float = 90) -> Iterator[Served]:
    """`tentacle serve --db DB --port FREE ARGS...`, up and answering; stopped afterwards."""
    port = free_port()
    proc = tentacle("serve", "--db", str(db), "--port", str(port), *args)
    try:
        assert proc.stdout is not None
        banner = proc.stdout.readline()
        served = Served(proc, port, banner)
        t_end = time.monotonic() + timeout
        while True:
            if proc.poll() is not None:
                raise AssertionError(f"serve ended ({proc.returncode}): {proc.stderr.read()}")  # type: ignore[union-attr]
            try:
                with socket.create_connection(("127.0.0.1", port), timeout=1):
                    break
            except OSError:
                if time.monotonic() > t_end:
                    raise AssertionError("serve did not start listening") from None
                time.sleep(0.1)
        yield served
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def token_in(banner: str) -> str:
    match = re.search(r"\?token=([A-Za-z0-9_\-]+)", banner)
    assert match, f"no token in {banner!r}"
    return match.group(1)


def write_campaign(
    folder: Path,
    name: str = "web",
    trials: int = 3,
    db: str = "r.db",
    extra: str = "",
    query: str = "",
) -> Path:
    """``folder/NAME.yaml``: a short campaign for the dashboard to show (3 measured cycles,
    2 initial trials, the default failure budget), ``extra`` (YAML text) appended."""
    return campaign.write_campaign(
        folder,
        name=name,
        file=f"{name}.yaml",
        trials=trials,
        cycles=3,
        db=db,
        extra=extra,
        query=query,
        optimiser={"initial_design": 2},
        failure_budget=None,
    )


# The two-objective campaign of the Pareto view's tests: tip deflection at most this (the
# 30 deg trials near f0 miss it, so some trials are infeasible and some are not).
PAIR_MAX_TIP_DEG = 24.0


def two_objective_db(folder: Path, trials: int = 8) -> Path:
    """``folder/r.db``: campaign ``pair``, TWI and thrust maximised under a tip-deflection
    constraint, ``trials`` trials on the twin (five of them the initial design)."""
    from tests.testing.cli import run_tentacle

    constraint = f"constraints:\n  - {{metric: tip_deflection, max_deg: {PAIR_MAX_TIP_DEG}}}\n"
    path = campaign.write_campaign(
        folder, trials=trials, cycles=3, name="pair", extra=constraint, **campaign.TWO_OBJECTIVES
    )
    done = run_tentacle("run", str(path), cwd=folder)
    assert done.returncode == 0, done.stderr[-3000:]
    return folder / "r.db"
