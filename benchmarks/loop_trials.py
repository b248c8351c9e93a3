"""The trials a few fixed campaigns leave, dumped to JSON: to show a change of the loop kept them.

``python -m benchmarks.loop_trials --out DIR [--compare OLD_DIR]``

Runs, as real ``tentacle`` subprocesses on the simulated rig (virtual time, so each is a
pure function of its file and seed):

- ``demo``: ``tentacle demo`` (campaigns/dry-run.yaml, 16 trials);
- ``single``: the tests' six-trial campaign (tests/testing/campaign.py), uninterrupted;
- ``resumed``: the same campaign killed with SIGKILL after two completed trials, then
  ``tentacle resume``; the kill's moment is the scheduler's, so only each slot's final
  attempt is dumped (its attempt number and the interrupted rows depend on that moment);
- ``worker``: the same campaign with ``budget.max_concurrent: 3`` run by one
  ``tentacle run --worker a`` (the multi-rig claim path, one worker: deterministic);
- ``workers``: two workers at once on it (which worker claims which slot is the race's, so
  only the slots completed, each once, and the campaign's end are dumped).

Each trial: index, attempt, frequency, amplitude, status, objective, phase and the proposal
(its two timings dropped), read back with ``sqlite3``. With ``--compare`` each file is
compared with the one of the same name in OLD_DIR and the differences printed (exit 1).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
TIMINGS = ("fit_seconds", "generation_seconds")


def _tentacle(*argv: str, cwd: Path) -> subprocess.Popen[str]:
    env = dict(os.environ, PYTHONPATH=str(REPO), COLUMNS="200")
    return subprocess.Popen(
        [sys.executable, "-m", "orchestrator", *argv],
        cwd=cwd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _finish(proc: subprocess.Popen[str], what: str) -> None:
    _, err = proc.communicate(timeout=900)
    if proc.returncode != 0:
        raise SystemExit(f"{what}: exit {proc.returncode}\n{err[-3000:]}")


def _trials(db: Path) -> list[dict[str, Any]]:
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=30)
    try:
        cur = con.execute(
            'SELECT "index", attempt, frequency_hz, amplitude_deg, status, objective, '
            'proposal_phase, proposal_json FROM trials ORDER BY "index", attempt'
        )
        out = []
        for row in cur.fetchall():
            proposal = json.loads(row[7]) if row[7] else None
            for key in TIMINGS:
                if proposal is not None:
                    proposal.pop(key, None)
            keys = ("index", "attempt", "frequency_hz", "amplitude_deg", "status", "objective")
            out.append(
                {**dict(zip(keys, row[:6], strict=True)), "phase": row[6], "proposal": proposal}
            )
        return out
    finally:
        con.close()


def _status(db: Path) -> list[Any]:
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=30)
    try:
        return list(con.execute("SELECT status, status_reason FROM campaigns").fetchone())
    finally:
        con.close()


def _campaign(folder: Path, **extra: Any) -> Path:
    sys.path.insert(0, str(REPO))
    from tests.testing.campaign import write_campaign

    return write_campaign(folder, **extra)


def demo(work: Path) -> dict[str, Any]:
    _finish(_tentacle("demo", "--out", str(work / "demo"), cwd=work), "demo")
    db = work / "demo" / "demo.db"
    return {"campaign": _status(db), "trials": _trials(db)}


def single(work: Path) -> dict[str, Any]:
    folder = work / "single"
    folder.mkdir()
    _finish(_tentacle("run", str(_campaign(folder)), cwd=folder), "single")
    return {"campaign": _status(folder / "r.db"), "trials": _trials(folder / "r.db")}


def resumed(work: Path) -> dict[str, Any]:
    folder = work / "resumed"
    folder.mkdir()
    db = folder / "r.db"
    proc = _tentacle("run", str(_campaign(folder)), cwd=folder)
    end = time.monotonic() + 600
    while time.monotonic() < end and proc.poll() is None:
        try:
            if sum(t["status"] == "completed" for t in _trials(db)) >= 2:
                break
        except sqlite3.OperationalError:
            pass
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.communicate()
    _finish(_tentacle("resume", "e2e", "--db", f"sqlite:///{db}", cwd=folder), "resume")
    last: dict[int, dict[str, Any]] = {}
    for t in _trials(db):
        last[t["index"]] = {k: v for k, v in t.items() if k != "attempt"}
    return {"campaign": _status(db), "trials": [last[i] for i in sorted(last)]}


def worker(work: Path) -> dict[str, Any]:
    folder = work / "worker"
    folder.mkdir()
    path = _campaign(folder, budget={"max_trials": 6, "max_concurrent": 3})
    _finish(_tentacle("run", str(path), "--worker", "a", cwd=folder), "worker")
    return {"campaign": _status(folder / "r.db"), "trials": _trials(folder / "r.db")}


def workers(work: Path) -> dict[str, Any]:
    folder = work / "workers"
    folder.mkdir()
    path = _campaign(folder, budget={"max_trials": 6, "max_concurrent": 3})
    procs = [_tentacle("run", str(path), "--worker", n, cwd=folder) for n in ("a", "b")]
    for n, p in zip(("a", "b"), procs, strict=True):
        _finish(p, f"worker {n}")
    trials = _trials(folder / "r.db")
    done = Counter(t["index"] for t in trials if t["status"] == "completed")
    return {
        "campaign": _status(folder / "r.db"),
        "completed_slots": sorted(done.items()),
        "statuses": sorted({t["status"] for t in trials}),
    }


SCENARIOS = {
    "demo": demo,
    "single": single,
    "resumed": resumed,
    "worker": worker,
    "workers": workers,
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--compare", type=Path)
    parser.add_argument("--only", choices=sorted(SCENARIOS))
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    names = [args.only] if args.only else list(SCENARIOS)
    differ = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            got = SCENARIOS[name](Path(tmp))
            text = json.dumps(got, indent=1, sort_keys=True)
            (args.out / f"{name}.json").write_text(text + "\n", encoding="utf-8")
            same = ""
            if args.compare is not None:
                old = (args.compare / f"{name}.json").read_text(encoding="utf-8").rstrip("\n")
                same = "identical" if old == text else "DIFFERENT"
                if old != text:
                    differ.append(name)
            rows = len(got.get("trials", got.get("completed_slots", [])))
            print(f"{name:8s} {rows:3d} rows  {got['campaign'][0]:10s} {same}")
    return 1 if differ else 0


if __name__ == "__main__":
    raise SystemExit(main())
