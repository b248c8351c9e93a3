"""A trial's lifecycle enforced by the store, on SQLite and on a real PostgreSQL server.

Independent truths: the moves a trial may make are written out here by hand (new ->
proposed | running, proposed -> running | final, running -> final, final -> nothing), every
other move is tried through the Store's public API, and the row is read back with the
driver itself (sqlite3 / psycopg), bypassing the Store, to see a refusal changed nothing.
The takeover race is staged with a real second PostgreSQL transaction holding the row.
"""

from __future__ import annotations

import contextlib
import sqlite3
import threading
import time
from typing import Any

import pytest

from orchestrator.store import Store
from orchestrator.store.errors import BadStatus, IllegalTransition, TrialClosed

FINAL = ("completed", "failed", "abandoned", "interrupted")
ALL = ("proposed", "running", *FINAL)
LEGAL = {("proposed", "running")} | {(old, f) for old in ("proposed", "running") for f in FINAL}


def raw(url: str, query: str, params: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """SQL straight through the driver, not the Store."""
    if url.startswith("sqlite"):
        with contextlib.closing(sqlite3.connect(url.removeprefix("sqlite:///"))) as con:
            return [tuple(r) for r in con.execute(query, params).fetchall()]
    import psycopg

    with psycopg.connect(url.replace("postgresql+psycopg", "postgresql")) as con:
        return [tuple(r) for r in con.execute(query.replace("?", "%s"), params).fetchall()]


def row(url: str, trial_id: int) -> tuple[Any, ...]:
    return raw(url, "SELECT status, reason, finished_at FROM trials WHERE id = ?", (trial_id,))[0]


def trial_in(store: Store, campaign_id: int, index: int, status: str) -> int:
    """A trial brought to ``status`` by the moves a campaign makes."""
    first = "proposed" if status == "proposed" else "running"
    tid = store.begin_trial(campaign_id, index, 1.0 + 0.01 * index, 10.0, None, status=first)
    if status in FINAL:
        store.mark_trial(tid, status, f"made {status}")
    return tid


def test_every_move_outside_the_table_is_refused_and_leaves_the_row(store_url: str) -> None:
    with Store.open(store_url) as store:
        cid = store.create_campaign("c", "name: c\n", "h", "0.1.0").id
        index = 0
        for old in ALL:
            for new in ALL:
                index += 1
                tid = trial_in(store, cid, index, old)
                before = row(store_url, tid)
                assert before[0] == old
                if (old, new) in LEGAL:
                    store.mark_trial(tid, new, "moved")
                    assert row(store_url, tid)[:2] == (new, "moved")
                    assert (row(store_url, tid)[2] is not None) == (new in FINAL)
                    continue
                error = TrialClosed if old in FINAL else IllegalTransition
                with pytest.raises(error, match=f"{old}"):
                    store.mark_trial(tid, new, "refused")
                assert row(store_url, tid) == before, (old, new)
                if new in FINAL:  # closing with results is the same move, refused the same
                    with pytest.raises(error):
                        store.finish_trial(tid, new, reason="refused", objective=0.5)
                    assert row(store_url, tid) == before, (old, new)


def test_a_new_trial_starts_proposed_or_running_only(store_url: str) -> None:
    with Store.open(store_url) as store:
        cid = store.create_campaign("c", "name: c\n", "h", "0.1.0").id
        for status in FINAL:
            with pytest.raises(IllegalTransition, match=f"cannot become '{status}'"):
                store.begin_trial(cid, 0, 1.0, 10.0, None, status=status)
        with pytest.raises(BadStatus, match="status"):
            store.begin_trial(cid, 0, 1.0, 10.0, None, status="exploded")
    assert raw(store_url, "SELECT count(*) FROM trials") == [(0,)]


def test_a_completed_trial_is_not_failed_nor_rerun(store_url: str) -> None:
    with Store.open(store_url) as store:
        cid = store.create_campaign("c", "name: c\n", "h", "0.1.0").id
        tid = store.begin_trial(cid, 0, 1.0, 10.0, None)
        store.finish_trial(tid, "completed", objective=0.3, scores={"twi": 0.3})
        before = row(store_url, tid)
        with pytest.raises(TrialClosed, match="already closed"):
            store.finish_trial(tid, "failed", reason="late")
        with pytest.raises(TrialClosed, match="already closed"):
            store.mark_trial(tid, "running", "back")
        # a resume settles only open trials: the completed one stays completed
        assert store.settle_running(cid) == []
    assert row(store_url, tid) == before
    assert raw(store_url, "SELECT twi FROM trials WHERE id = ?", (tid,)) == [(0.3,)]


def _waiting_on_a_lock(url: str) -> bool:
    query = "SELECT count(*) FROM pg_stat_activity WHERE wait_event_type = 'Lock'"
    return raw(url, query)[0][0] > 0


def test_a_trial_settled_meanwhile_is_not_overwritten(postgres_url: str) -> None:
    """The takeover race: another process settles the trial after this one read it."""
    import psycopg

    with Store.open(postgres_url) as store:
        cid = store.create_campaign("c", "name: c\n", "h", "0.1.0").id
        tid = store.begin_trial(cid, 0, 1.0, 10.0, None)
        other = psycopg.connect(postgres_url.replace("postgresql+psycopg", "postgresql"))
        other.execute(  # the row held, not yet committed, by a takeover in progress
            "UPDATE trials SET status = 'interrupted', reason = 'taken over' WHERE id = %s",
            (tid,),
        )
        errors: list[BaseException] = []

        def close() -> None:
            try:
                store.finish_trial(tid, "completed", objective=0.9, scores={"twi": 0.9})
            except BaseException as exc:  # handed to the test thread
                errors.append(exc)

        closing = threading.Thread(target=close)
        closing.start()
        deadline = time.monotonic() + 20
        while not _waiting_on_a_lock(postgres_url) and time.monotonic() < deadline:
            time.sleep(0.05)
        other.commit()
        other.close()
        closing.join(timeout=30)
    assert len(errors) == 1 and isinstance(errors[0], TrialClosed), errors
    assert row(postgres_url, tid)[:2] == ("interrupted", "taken over")
    assert raw(postgres_url, "SELECT twi FROM trials WHERE id = ?", (tid,)) == [(None,)]


def test_a_write_with_a_stale_lease_token_is_refused(store_url: str) -> None:
    """A worker whose trial was taken over (its lease token moved on) writes no status."""
    from orchestrator.store.claims import Claim, NewTrial, WorkerInfo
    from orchestrator.store.coordination import Coordinator
    from orchestrator.store.leases import LeaseLost

    def first_slot(trials: Any, running: Any) -> NewTrial:
        return NewTrial(0, 1.0, 10.0, None, 0.0, {"phase": "test"})

    with Store.open(store_url) as store:
        cid = store.create_campaign("c", "name: c\n", "h", "0.1.0").id
    with Store.open(store_url) as a_store, Store.open(store_url) as b_store:
        a = Coordinator(a_store, cid, WorkerInfo("a", grace_seconds=0.5))
        b = Coordinator(b_store, cid, WorkerInfo("b", grace_seconds=30))
        a.join(), b.join()
        mine = a.claim(first_slot)
        assert isinstance(mine, Claim)
        time.sleep(0.8)  # no heartbeat: b's claim settles a's trial and moves the token on
        theirs = b.claim(first_slot)
        assert isinstance(theirs, Claim) and theirs.settled == (mine.trial_id,)
        before = row(store_url, mine.trial_id)
        assert before[0] == "interrupted"
        for status in ("failed", "abandoned", "interrupted"):
            with pytest.raises(LeaseLost, match="lost the lease"):
                a_store.mark_trial(mine.trial_id, status, "late")
        assert row(store_url, mine.trial_id) == before
        assert raw(
            store_url, "SELECT token FROM trial_leases WHERE trial_id = ?", (mine.trial_id,)
        ) == [(2,)]
        b.finished()
        a.finished()
