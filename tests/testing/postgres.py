"""A throwaway PostgreSQL server for the tests: Debian's initdb and pg_ctl, no mocks.

One server per test session (``postgres_server`` in conftest.py), started into a short
folder under /tmp on a free local port and stopped at the end; each test that wants a
database gets a fresh one (``CREATE DATABASE``), so tests never see each other's rows.

Why these choices:
- the server listens on TCP 127.0.0.1 only (``unix_socket_directories=''``): CI's TMPDIR is
  ~130 characters deep and a unix socket path must stay under 107 bytes;
- initdb refuses to run as root, so as root the server runs as Debian's ``postgres`` user
  (``runuser``), in a folder that user owns;
- fsync and synchronous commit are off: the data is thrown away, and durability on disk is
  not what these tests are about (SQLite's tests cover power-cut durability).

In CI (``CI`` set) a missing PostgreSQL is a failure, never a skip: the CI machine installs
it through system-packages.txt (``make system-deps``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import glob
import itertools
import os
import shutil
import socket
import subprocess
import tempfile
from collections.abc import Iterator
from pathlib import Path

SUPERUSER = "tentacle"
# Over TCP the server asks for a password (scram-sha-256), as a lab's server would: so the
# tests can show what a wrong one does. Throwaway: the server lives for one test session.
PASSWORD = "tentacle-test-only"


class PostgresMissing(Exception):
    """initdb / pg_ctl are not installed (Debian package ``postgresql``)."""


@dataclasses.dataclass
class PostgresServer:
    port: int
    folder: Path
    options: str = ""  # pg_ctl -o: what start() starts it with again
    _names: Iterator[int] = dataclasses.field(default_factory=itertools.count)

    def stop(self) -> None:
        """Stop the server as a restart does (``-m fast``: every connection is cut).

        Only for a server of the test's own (``running_server()``), never the session's."""
        data = str(self.folder / "data")
        _run([str(binaries() / "pg_ctl"), "-D", data, "-m", "fast", "-w", "stop"], "pg_ctl stop")

    def start(self) -> None:
        """Start a stopped server again, on the same port with the same data."""
        _run(
            [
                str(binaries() / "pg_ctl"),
                *("-D", str(self.folder / "data"), "-l", str(self.folder / "server.log")),
                *("-o", self.options, "-w", "-t", "60", "start"),
            ],
            "pg_ctl start",
        )

    def url(self, database: str = "postgres", driver: str = "postgresql+psycopg") -> str:
        return f"{driver}://{SUPERUSER}:{PASSWORD}@127.0.0.1:{self.port}/{database}"

    def connect(self, database: str = "postgres") -> object:
        """A plain psycopg connection (autocommit): the tests' independent look at the rows."""
        import psycopg

        return psycopg.connect(
            host="127.0.0.1",
            port=self.port,
            user=SUPERUSER,
            password=PASSWORD,
            dbname=database,
            autocommit=True,
        )

    def new_database(self, prefix: str = "t") -> str:
        """A fresh, empty database; its SQLAlchemy URL."""
        name = f"{prefix}_{os.getpid()}_{next(self._names)}"
        with self.connect() as con:  # type: ignore[attr-defined]
            con.execute(f'CREATE DATABASE "{name}"')
        return self.url(name)


def binaries() -> Path:
    """The folder with Debian's initdb and pg_ctl (the newest installed major version)."""
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/pg_ctl"), key=_major)
    if found:
        return Path(found[-1]).parent
    on_path = shutil.which("pg_ctl")
    if on_path and shutil.which("initdb"):
        return Path(on_path).parent
    raise PostgresMissing(
        "PostgreSQL is not installed (no /usr/lib/postgresql/*/bin/pg_ctl): run "
        "`make system-deps` (Debian package 'postgresql')"
    )


def _major(path: str) -> int:
    try:
        return int(Path(path).parent.parent.name)
    except ValueError:
        return 0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _as_server_user(argv: list[str]) -> list[str]:
    if os.geteuid() != 0:
        return argv
    return ["runuser", "-u", "postgres", "--", *argv]


def _run(argv: list[str], what: str) -> None:
    done = subprocess.run(
        _as_server_user(argv), capture_output=True, text=True, timeout=120, check=False
    )
    if done.returncode != 0:
        raise RuntimeError(f"{what} failed ({done.returncode}): {done.stderr or done.stdout}")


@contextlib.contextmanager
def running_server() -> Iterator[PostgresServer]:
    """Start a server (initdb + pg_ctl start); stop it and remove its folder afterwards."""
    bin_dir = binaries()
    folder = Path(tempfile.mkdtemp(prefix="tpg", dir="/tmp"))  # short, whatever TMPDIR is
    data = folder / "data"
    if os.geteuid() == 0:
        shutil.chown(folder, "postgres", "postgres")
    port = free_port()
    options = (
        f"-p {port} -c listen_addresses=127.0.0.1 -c unix_socket_directories='' "
        "-c fsync=off -c synchronous_commit=off -c full_page_writes=off "
        "-c max_connections=200"
    )
    started = False
    pwfile = folder / "pw"
    pwfile.write_text(PASSWORD + "\n")
    if os.geteuid() == 0:
        shutil.chown(pwfile, "postgres", "postgres")
    try:
        _run(
            [
                str(bin_dir / "initdb"),
                *("-D", str(data), "-U", SUPERUSER, f"--pwfile={pwfile}"),
                *("--auth-host=scram-sha-256", "--auth-local=trust"),
                *("-E", "UTF8", "--no-sync", "--no-instructions"),
            ],
            "initdb",
        )
        _run(
            [
                str(bin_dir / "pg_ctl"),
                *("-D", str(data), "-l", str(folder / "server.log")),
                *("-o", options, "-w", "-t", "60", "start"),
            ],
            "pg_ctl start",
        )
        started = True
        yield PostgresServer(port, folder, options)
    finally:
        if started:
            with contextlib.suppress(Exception):
                _run(
                    [str(bin_dir / "pg_ctl"), "-D", str(data), "-m", "immediate", "stop"],
                    "pg_ctl stop",
                )
        shutil.rmtree(folder, ignore_errors=True)
