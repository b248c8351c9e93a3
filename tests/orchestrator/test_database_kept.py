"""A results database that keeps no data is refused, whichever way the URL says so (issue 25).

SQLite has many spellings for "in memory" or "a temporary file"; before, the guard matched a
few of them and a campaign into ``file:?uri=true`` (or the ``memdb`` VFS) ran to "budget
reached", exited 0 and wrote nothing. Now SQLite is asked after connecting. The truth each
case is held to is SQLite's documented behaviour for that URI form, and the CLI is run as a
user runs it: exit 2, one ``error:`` line, no traceback, nothing on disk. The first form is
given to the real program as a subprocess; the others reach the same ``main`` in this
process (the URL is read, and SQLite asked, in the program's own code either way).
"""

from __future__ import annotations

import sqlite3
from pathlib import Path
from typing import Any

import pytest

from tests.testing.refusals import campaign, exit_out_err, listing, refused

# Every form found that SQLite keeps in memory or in a temporary file it deletes on close.
UNKEPT = [
    "sqlite://",
    "sqlite:///",
    "sqlite:///:memory:",
    "sqlite+pysqlite://",
    "sqlite+pysqlite:///:memory:",
    "sqlite:///file::memory:?uri=true",
    "sqlite:///file:memdb1?mode=memory&cache=shared&uri=true",
    "sqlite+pysqlite:///file:memdb1?mode=memory&cache=shared&uri=true",
    "sqlite:///file:memdb2?uri=true&mode=%6Demory",  # percent-encoded "memory"
    "sqlite:///file:%3Amemory%3A?uri=true",  # percent-encoded ":memory:"
    "sqlite:///file:?uri=true",  # an empty name: a temporary file, deleted on close
    "sqlite:///file:?mode=rwc&cache=shared&uri=true",
    "sqlite:///file:kept?vfs=memdb&uri=true",  # the memdb VFS: a name, but no file
    "sqlite:///file:/kept?vfs=memdb&uri=true",
]


def _campaign(folder: Path, database: str) -> None:
    (folder / "c.yaml").write_text(campaign(database=database))


def _one_error_line(err: str) -> None:
    assert err.count("error:") == 1, err


def _how(url: str, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> Any:
    """None (a subprocess) for the first form, else what running in this process takes."""
    return None if url == UNKEPT[0] else (capsys, monkeypatch)


@pytest.mark.parametrize("url", UNKEPT)
def test_a_campaign_file_database_kept_nowhere_is_refused_by_check_and_run(
    tmp_path: Path, url: str, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    _campaign(tmp_path, url)
    here = _how(url, capsys, monkeypatch)
    for command in ("check", "run"):
        err = refused([command, "c.yaml"], tmp_path, "c.yaml", "in-memory", url, here=here)
        _one_error_line(err)


@pytest.mark.parametrize("url", UNKEPT)
def test_run_db_kept_nowhere_is_refused(
    tmp_path: Path, url: str, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    _campaign(tmp_path, "sqlite:///r.db")
    args = ["run", "c.yaml", "--db", url]
    here = _how(url, capsys, monkeypatch)
    err = refused(args, tmp_path, "--db", "in-memory", url, here=here)
    _one_error_line(err)


@pytest.mark.parametrize("url", ["sqlite:///file:r.db?uri=true", "sqlite:///r.db", "r.db"])
def test_a_real_file_is_accepted_and_keeps_the_trials(tmp_path: Path, url: str) -> None:
    _campaign(tmp_path, "sqlite:///r.db" if "://" not in url else url)
    before = listing(tmp_path)
    rc, _out, err = exit_out_err("check", "c.yaml", cwd=tmp_path)
    assert rc == 0, err
    assert listing(tmp_path) == before  # asking SQLite left no file behind
    rc, _out, err = exit_out_err("run", "c.yaml", "--db", url, cwd=tmp_path)
    assert rc == 0, err
    with sqlite3.connect(tmp_path / "r.db") as conn:
        kept = conn.execute("SELECT count(*) FROM trials WHERE status = 'completed'").fetchone()
    assert kept == (2,)  # the campaign's budget: two trials, both on disk
