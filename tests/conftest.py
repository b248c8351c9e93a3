"""Test-suite configuration.

In CI (``CI`` set, as `.ci/run` runs) hypothesis draws its examples from a fixed seed, so a
run is reproducible and a red build can be replayed; locally it explores afresh each run.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

# One torch/OpenMP thread per process, this one and every `tentacle` it starts: the suite runs
# 3 workers on 2 cores, a GP of tens of points gains nothing from a second thread, and
# oversubscribed threads spin (a 30-trial campaign: 54 CPU s against 66 with two threads).
# Set before anything imports torch; a thread count the caller set is kept.
os.environ.setdefault("OMP_NUM_THREADS", "1")

from hypothesis import settings

settings.register_profile("ci", derandomize=True, database=None, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")


# ---------------------------------------------------------------- databases (issue 18)
# One PostgreSQL server per session (tests/testing/postgres.py); tests that take
# ``store_url`` run once on an SQLite file and once on a fresh PostgreSQL database.

import pytest  # noqa: E402

from tests.testing.postgres import PostgresMissing, PostgresServer, running_server  # noqa: E402

BACKENDS = ("sqlite", "postgresql")


@pytest.fixture(scope="session")
def postgres_server() -> Iterator[PostgresServer]:
    try:
        with running_server() as server:
            yield server
    except PostgresMissing as exc:
        if os.environ.get("CI"):
            pytest.fail(f"CI must run the PostgreSQL tests: {exc}")
        pytest.skip(str(exc))


@pytest.fixture
def postgres_url(postgres_server: PostgresServer) -> str:
    """A fresh, empty PostgreSQL database of its own for one test."""
    return postgres_server.new_database()


@pytest.fixture(params=BACKENDS)
def backend(request: pytest.FixtureRequest) -> str:
    return str(request.param)


@pytest.fixture
def store_url(backend: str, tmp_path: Path, request: pytest.FixtureRequest) -> str:
    """An empty results database on each backend in turn (an SQLite file, a PG database)."""
    if backend == "sqlite":
        return f"sqlite:///{tmp_path / 'results.db'}"
    return str(request.getfixturevalue("postgres_url"))
