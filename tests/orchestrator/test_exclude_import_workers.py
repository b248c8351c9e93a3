"""Exclusion and import on a campaign shared by two workers (real ``tentacle run --worker``
processes on real-time simulated rigs), on SQLite and on PostgreSQL.

Independent truths: every proposal's stored ``computed_from`` is re-derived in the test by
the project's proposer on the observation list the test builds from the raw rows (psycopg or
sqlite3, no Store); the imported file is the test's own.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import pytest

from tests.testing.cli import run
from tests.testing.workers import Rows, wait_until, worker, write

SQL = (
    'SELECT t.id, t."index", t.status, t.frequency_hz, t.amplitude_deg, t.twi, '
    "t.duration_seconds, t.proposal_phase, t.proposal_json, l.worker FROM trials t "
    'LEFT JOIN trial_leases l ON l.trial_id = t.id ORDER BY t."index", t.attempt'
)


def _observation(r: tuple[Any, ...]) -> Any:
    from orchestrator.optimiser import Observation

    if r[2] == "completed":
        return Observation(r[3], r[4], r[5], "completed", r[6] or None, rig=r[9])
    return Observation(r[3], r[4], None, "abandoned", rig=r[9])


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_two_workers_leave_an_excluded_trial_out_and_use_imported_ones(
    backend: str, tmp_path: Path, request: pytest.FixtureRequest, capsys: pytest.CaptureFixture[str]
) -> None:
    from orchestrator.campaign.setup import build_proposer
    from orchestrator.config import load_campaign
    from orchestrator.optimiser import Setting

    server = request.getfixturevalue("postgres_server") if backend == "postgresql" else None
    db = request.getfixturevalue("postgres_url") if server else str(tmp_path / "r.db")
    budget = 10
    path = write(tmp_path, trials=budget, cycles=3)
    rows = Rows(server, db, tmp_path)
    procs = [worker(path, name, db, tmp_path) for name in ("a", "b")]
    done = wait_until(lambda: [r for r in rows(SQL) if r[2] == "completed"], procs)
    excluded = done[0]
    # In this process (no interpreter to start): the workers go on claiming meanwhile.
    code, _, err = run(
        capsys, "results", "exclude", "shared", str(excluded[1]), "--reason", "leak", "--db", db
    )
    assert code == 0, err
    source = tmp_path / "earlier.csv"
    earlier = [(1.2, 20.0, 0.61), (2.0, 10.0, 0.42)]
    with source.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["index", "status", "frequency_hz", "amplitude_rad", "twi"])
        for i, (f_hz, a_deg, twi) in enumerate(earlier):
            w.writerow([i, "completed", f_hz, math.radians(a_deg), twi])
    code, _, err = run(capsys, "results", "import", "shared", str(source), "--db", db)
    assert code == 0, err
    for p in procs:
        assert p.wait(timeout=300) == 0, p.stderr.read() if p.stderr else ""
    final = rows(SQL)
    by_id = {r[0]: r for r in final}
    imported = [r for r in final if r[7] == "imported"]
    assert [(r[3], round(r[4], 9), r[5]) for r in imported] == earlier
    ran = {r[1] for r in final if r[2] == "completed" and r[7] != "imported"}
    assert len(ran) == budget  # imports count toward no budget; the excluded slot stays
    assert excluded[1] in ran
    proposer = build_proposer(load_campaign(path))
    saw_both = 0
    for r in final:
        details = json.loads(r[8] or "{}")
        if details.get("phase") != "model":
            continue
        cf = details["computed_from"]
        observed = [by_id[i] for i in cf["observed_trial_ids"]]
        if {t[0] for t in imported} <= set(cf["observed_trial_ids"]):
            assert excluded[0] not in cf["observed_trial_ids"]  # excluded before the import
            saw_both += 1
        pending = [Setting(p["frequency_hz"], p["amplitude_deg"]) for p in cf["pending"]]
        again = proposer.propose(
            [_observation(o) for o in observed],
            cf["warm_start"],
            pending,
            pending_rigs=[p["worker"] for p in cf["pending"]],
            rig=cf["rig"],
        )
        assert (again.setting.frequency_hz, again.setting.amplitude_deg) == (r[3], r[4])
    assert saw_both >= 1
