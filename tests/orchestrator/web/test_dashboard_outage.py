"""The dashboard over a PostgreSQL server that stops mid-session (a restart, a crash).

Independent truths: a real PostgreSQL server of this test's own, stopped with ``pg_ctl -m
fast`` and started again; the real ``tentacle serve`` process; plain HTTP requests. Every page
and API answers 503 saying the database is not answering (never a 500 with a traceback), and
the same server answers again once the database is back.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.testing.cli import run_tentacle
from tests.testing.dashboard import serving, write_campaign
from tests.testing.postgres import PostgresMissing, running_server

# The pages and documents that read the database ("/" is a shell its script fills in).
PATHS = ("/api/campaigns", "/api/campaigns/web/trials", "/campaigns/web", "/api/state")


def test_a_database_that_stops_answering_is_503_then_answers_again(tmp_path: Path) -> None:
    try:
        server_cm = running_server()
        server = server_cm.__enter__()
    except PostgresMissing as exc:
        pytest.fail(f"PostgreSQL is needed for this test: {exc}")
    try:
        url = server.new_database("dash")
        path = write_campaign(tmp_path, trials=2)
        done = run_tentacle("run", str(path), "--db", url, cwd=tmp_path)
        assert done.returncode == 0, done.stderr[-3000:]
        with serving(url) as srv:
            assert all(srv.get(p)[0] == 200 for p in PATHS)
            server.stop()
            for p in PATHS:
                status, _, body = srv.get(p)
                assert status == 503, (p, status, body[:300])
                assert b"not answering" in body and b"Traceback" not in body
            server.start()
            assert all(srv.get(p)[0] == 200 for p in PATHS)
    finally:
        server_cm.__exit__(None, None, None)
