"""Claiming trials with several workers: one suite on SQLite and on a real PostgreSQL server.

Independent truths: real threads, each with its own Store (its own connections), race for
the same campaign; what they left is read back with the driver itself; a lease goes stale
by the clock (a worker that stops renewing), and the old holder's write is refused by the
database's own row, not by any flag this process keeps.
"""

from __future__ import annotations

import threading
import time
from collections import Counter
from collections.abc import Sequence

import pytest

from orchestrator.store import Store
from orchestrator.store.claims import Claim, NewTrial, NoTrial, WorkerInfo
from orchestrator.store.coordination import Coordinator
from orchestrator.store.leases import LeaseHeld, LeaseLost, new_owner

BUDGET = 12
CONCURRENT = 3


def budget_choose(budget: int, concurrent: int, think_s: float = 0.0):
    """A minimal scheduler: re-run interrupted slots first, else the next index."""

    def choose(trials: Sequence, running: Sequence) -> NewTrial | NoTrial:
        last: dict[int, object] = {}
        for t in trials:
            last[t.index] = t
        finished = sum(1 for t in last.values() if t.status == "completed")
        if finished >= budget:
            return NoTrial("budget reached", final=not running)
        if len(running) >= concurrent or finished + len(running) >= budget:
            return NoTrial("as many running as allowed", final=False)
        time.sleep(think_s)  # a proposal takes time: the race window is wide open
        retry = [t.index for t in last.values() if t.status == "interrupted"]
        index = min(retry) if retry else max(last, default=-1) + 1
        return NewTrial(index, 1.0 + 0.1 * index, 10.0, None, 0.0, {"phase": "test"})

    return choose


def new_campaign(url: str) -> int:
    with Store.open(url) as store:
        return store.create_campaign("shared", "name: shared\n", "h", "0.1.0").id


def work(url: str, campaign_id: int, name: str, claimed: list[int], errors: list[str]) -> None:
    try:
        with Store.open(url) as store:
            worker = Coordinator(store, campaign_id, WorkerInfo(name, rig=f"sim://{name}"))
            worker.join()
            choose = budget_choose(BUDGET, CONCURRENT, think_s=0.01)
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:
                got = worker.claim(choose)
                if isinstance(got, NoTrial):
                    if got.final:
                        break
                    time.sleep(0.01)
                    continue
                claimed.append(got.index)
                store.finish_trial(got.trial_id, "completed", objective=0.5, scores={"twi": 0.5})
                worker.finished()
            worker.leave()
    except Exception as exc:  # reported by the test, not lost in a thread
        errors.append(f"{name}: {type(exc).__name__}: {exc}")


def test_racing_workers_claim_each_slot_once_and_never_overrun_the_budget(store_url: str) -> None:
    campaign_id = new_campaign(store_url)
    claimed: list[int] = []
    errors: list[str] = []
    threads = [
        threading.Thread(target=work, args=(store_url, campaign_id, f"w{i}", claimed, errors))
        for i in range(4)
    ]
    for th in threads:
        th.start()
    for th in threads:
        th.join(timeout=120)
    assert errors == []
    assert sorted(claimed) == list(range(BUDGET))  # each slot once, none beyond the budget
    with Store.open(store_url, readonly=True) as store:
        trials = store.trials(campaign_id)
    assert Counter(t.status for t in trials) == {"completed": BUDGET}
    assert [t.attempt for t in trials] == [1] * BUDGET


def test_a_proposal_in_progress_does_not_hold_the_other_workers_back(store_url: str) -> None:
    """Worker a's proposal (its ``choose``) waits until worker b has claimed: b must get its
    trial meanwhile (the lock is not held while proposing), and a, whose snapshot is then
    stale, must decide again on the new state and take the next slot, not b's."""
    campaign_id = new_campaign(store_url)
    b_claimed = threading.Event()
    calls: list[int] = []
    plain = budget_choose(BUDGET, CONCURRENT)

    def slow_choose(trials: Sequence, running: Sequence) -> NewTrial | NoTrial:
        calls.append(len(trials))
        if len(calls) == 1:
            assert b_claimed.wait(timeout=20), "worker b could not claim while a proposed"
        return plain(trials, running)

    results: dict[str, object] = {}

    def run_a() -> None:
        with Store.open(store_url) as store:
            a = Coordinator(store, campaign_id, WorkerInfo("a"))
            a.join()
            try:
                results["a"] = a.claim(slow_choose)
            except BaseException as exc:  # reported below
                results["a"] = exc

    thread = threading.Thread(target=run_a)
    thread.start()
    while not calls:
        time.sleep(0.01)
    with Store.open(store_url) as store:
        b = Coordinator(store, campaign_id, WorkerInfo("b"))
        b.join()
        got_b = b.claim(plain)
        b_claimed.set()
    thread.join(timeout=60)
    got_a = results["a"]
    assert isinstance(got_b, Claim) and got_b.index == 0
    assert isinstance(got_a, Claim), got_a
    assert got_a.index == 1  # decided again after b's claim, not on the stale snapshot
    assert calls == [0, 1]  # the first decision saw no trial, the second saw b's


def test_a_stale_trial_is_settled_rerun_and_its_old_worker_fenced_out(store_url: str) -> None:
    campaign_id = new_campaign(store_url)
    choose = budget_choose(2, 2)
    with Store.open(store_url) as a_store, Store.open(store_url) as b_store:
        a = Coordinator(a_store, campaign_id, WorkerInfo("a", grace_seconds=0.5))
        b = Coordinator(b_store, campaign_id, WorkerInfo("b", grace_seconds=30))
        a.join(), b.join()
        first = a.claim(choose)
        assert isinstance(first, Claim) and first.index == 0
        time.sleep(0.7)  # a sends no heartbeat: its trial's lease expires
        second = b.claim(choose)
        assert isinstance(second, Claim)
        assert second.settled == (first.trial_id,)
        assert (second.index, second.attempt) == (0, 2)  # the slot is re-run
        b_store.finish_trial(second.trial_id, "completed", objective=0.9, scores={"twi": 0.9})
        b.finished()
        # a wakes up and tries to close its trial: refused, nothing written
        with pytest.raises(LeaseLost, match="lost the lease of trial 0"):
            a_store.finish_trial(first.trial_id, "completed", objective=0.1, scores={"twi": 0.1})
        a.renew()
        assert a.lost.is_set()
        a.finished()
        rows = [(t.index, t.attempt, t.status, t.twi) for t in b_store.trials(campaign_id)]
    assert rows == [(0, 1, "interrupted", None), (0, 2, "completed", 0.9)]


def test_a_renewed_lease_is_not_taken(store_url: str) -> None:
    campaign_id = new_campaign(store_url)
    choose = budget_choose(4, 4)
    with Store.open(store_url) as a_store, Store.open(store_url) as b_store:
        a = Coordinator(a_store, campaign_id, WorkerInfo("a", grace_seconds=0.6))
        b = Coordinator(b_store, campaign_id, WorkerInfo("b"))
        first = a.claim(choose)
        for _ in range(4):
            time.sleep(0.25)
            a.renew()
        second = b.claim(choose)
        assert isinstance(first, Claim) and isinstance(second, Claim)
        assert second.settled == () and second.index == 1
        a_store.finish_trial(first.trial_id, "completed", objective=0.2, scores={"twi": 0.2})
        assert not a.lost.is_set()


def test_worker_names_and_single_runs_exclude_each_other(store_url: str) -> None:
    campaign_id = new_campaign(store_url)
    with Store.open(store_url) as one, Store.open(store_url) as two:
        # A grace long enough that a loaded machine's next two statements run inside it.
        first = Coordinator(one, campaign_id, WorkerInfo("rig-a", grace_seconds=3.0))
        first.join()
        with pytest.raises(LeaseHeld, match="called 'rig-a' is running already"):
            Coordinator(two, campaign_id, WorkerInfo("rig-a")).join()
        with pytest.raises(LeaseHeld, match="worker"):
            two.claim_lease(campaign_id, new_owner())  # a single-process run is refused
        time.sleep(3.1)  # rig-a stopped renewing: a restarted rig-a may rejoin
        Coordinator(two, campaign_id, WorkerInfo("rig-a")).join()
    with Store.open(store_url) as three, Store.open(store_url) as four:
        other = new_campaign_named(three, "solo")
        three.claim_lease(other, new_owner())
        with pytest.raises(LeaseHeld, match="single-worker run"):
            Coordinator(four, other, WorkerInfo("w")).claim(budget_choose(1, 1))


def new_campaign_named(store: Store, name: str) -> int:
    return store.create_campaign(name, f"name: {name}\n", "h", "0.1.0").id


def test_workers_opening_a_new_database_at_once_create_its_schema_once(store_url: str) -> None:
    # The first thing every worker does: several at the same moment on an empty database.
    errors: list[str] = []

    def open_it() -> None:
        try:
            Store.open(store_url).close()
        except Exception as exc:
            errors.append(f"{type(exc).__name__}: {exc}")

    threads = [threading.Thread(target=open_it) for _ in range(4)]
    for th in threads:
        th.start()
    for th in threads:
        th.join(timeout=60)
    assert errors == []
    with Store.open(store_url, readonly=True) as store:
        assert store.list_campaigns() == []
