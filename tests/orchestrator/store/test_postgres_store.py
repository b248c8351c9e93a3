"""PostgreSQL as the results database: a real server, real errors, the real CLI.

Independent truths: the server is Debian's PostgreSQL started by tests/testing/postgres.py;
what a campaign wrote is read back with psycopg directly (not through the Store); the
failures are the server's own (nobody listening on a port, a wrong password, a database
that does not exist).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from orchestrator.database_url import cli_db_url
from orchestrator.errors import UserInputError
from orchestrator.store import Store, StoreError
from tests.testing.campaign import write_campaign
from tests.testing.cli import finished, tentacle
from tests.testing.postgres import PASSWORD, SUPERUSER, PostgresServer, free_port


def flat(text: str) -> str:
    return " ".join(text.split())


def test_the_driver_is_made_explicit_and_other_drivers_are_refused() -> None:
    assert cli_db_url("postgresql://u@h:5432/t") == "postgresql+psycopg://u@h:5432/t"
    assert cli_db_url("postgres://u@h/t") == "postgresql+psycopg://u@h/t"
    assert cli_db_url("postgresql+psycopg://u@h/t") == "postgresql+psycopg://u@h/t"
    with pytest.raises(UserInputError, match="through psycopg 3"):
        cli_db_url("postgresql+psycopg2://u@h/t")
    with pytest.raises(UserInputError, match="names no database"):
        cli_db_url("postgresql+psycopg://u@h:5432")
    with pytest.raises(StoreError, match="names no database"):
        Store.open("postgresql+psycopg://u@h:5432/")


def test_nobody_listening_is_a_clear_store_error() -> None:
    url = f"postgresql+psycopg://{SUPERUSER}@127.0.0.1:{free_port()}/tentacle"
    with pytest.raises(StoreError, match="no PostgreSQL server answers") as err:
        Store.open(url)
    assert "127.0.0.1" in str(err.value)


def test_a_wrong_password_and_a_missing_database_are_clear_store_errors(
    postgres_server: PostgresServer,
) -> None:
    good = postgres_server.url("postgres")
    wrong = good.replace(PASSWORD, "not-the-password")
    with pytest.raises(StoreError, match="refused the user name or password") as err:
        Store.open(wrong)
    assert "not-the-password" not in str(err.value)  # the password is never printed
    with pytest.raises(StoreError, match="createdb") as err:
        Store.open(postgres_server.url("no_such_database"))
    assert "no_such_database" in str(err.value)


def test_cli_on_a_missing_database_exits_2_without_a_traceback(
    postgres_server: PostgresServer, tmp_path: Path
) -> None:
    url = postgres_server.url("no_such_database")
    rc, _, err = finished(tentacle("results", "list", "--db", url, cwd=tmp_path))
    assert rc == 2, err
    assert "Traceback" not in err and "does not exist" in flat(err)
    assert PASSWORD not in err


def test_read_only_commands_cannot_write(postgres_url: str) -> None:
    Store.open(postgres_url).close()
    with (
        Store.open(postgres_url, readonly=True) as store,
        pytest.raises(StoreError, match="read-only"),
    ):
        store.create_campaign("x", "name: x\n", "h", "0.1.0")
    with Store.open(postgres_url) as store:
        assert store.list_campaigns() == []


@pytest.mark.slow
def test_a_campaign_runs_and_is_queried_on_postgresql(
    postgres_server: PostgresServer, postgres_url: str, tmp_path: Path
) -> None:
    path = write_campaign(tmp_path, trials=3)
    rc, _, err = finished(tentacle("run", str(path), "--db", postgres_url, cwd=tmp_path))
    assert rc == 0, err[-3000:]
    name = postgres_url.rsplit("/", 1)[1]
    with postgres_server.connect(name) as con:  # type: ignore[attr-defined]
        got = con.execute(
            'SELECT "index", status, twi FROM trials ORDER BY "index", attempt'
        ).fetchall()
    assert [(i, s) for i, s, _ in got] == [(i, "completed") for i in range(3)]
    assert all(twi is not None for *_, twi in got)
    assert not (tmp_path / "r.db").exists()  # --db won over the file's database

    rc, out, err = finished(
        tentacle("results", "list", "--db", postgres_url, "--json", cwd=tmp_path)
    )
    assert rc == 0, err
    (campaign,) = json.loads(out)["campaigns"]
    assert (campaign["name"], campaign["status"], campaign["trials"]) == ("e2e", "completed", 3)
    rc, out, err = finished(
        tentacle("results", "show", "e2e", "--db", postgres_url, "--json", cwd=tmp_path)
    )
    assert rc == 0, err
    shown = json.loads(out)
    assert [round(t["twi"], 12) for t in shown["trials"]] == [round(t, 12) for *_, t in got]
