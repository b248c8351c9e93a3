"""Several rigs on one campaign: throughput, sample efficiency, coordination overhead.

``python -m benchmarks.bench_multi_rig [--only throughput|efficiency|overhead]
[--trials 12] [--protocol lab|short] [--cycles 3] [--seeds 40] [--budget 30]
[--sizes 100,1000] [--postgres URL]``

Throughput: the same 12-trial campaign run by 1 worker, then by 3, as real
``tentacle run --worker`` processes on real-time simulated rigs (``sim://...&realtime=1``:
the twin paced to the wall clock, as a tank is, and the protocol's settle and rest waited
out). By default each trial runs the lab campaign's protocol (campaigns/dragonskin.yaml:
settle 2 s, 2 + 10 cycles, rest 5 s); ``--protocol short --cycles N`` plays 1 + N cycles
with no waits. Two clocks: the wall time from the first process's start to the last one's
exit (start-up and shut-down of every process included: on one computer three workers
import torch and load the estimator on the same cores at once), and the campaign's span,
from the first trial's start to the last trial's end (what grows with the budget; with real
rigs each worker has its own computer). Goal: 3 workers in
at most 0.4x the time of 1.

Sample efficiency: trials (in the order they were claimed) until one comes within 2 % of the
twin's best TWI, for 3 workers against the sequential campaign, median over seeds. The
landscape is bench_optimiser's (the Dragon Skin twin's noise-free TWI on the paper's space);
the 3 workers are simulated in one process: a trial lasts its waveform's duration (warm-up
plus measured cycles at the trial's frequency), and each proposal is made while the other
two run, with their settings pending (the kriging believer). Goal: at most 1.3x.

Coordination overhead per trial on PostgreSQL (a throwaway server from Debian's binaries,
or ``--postgres URL``) with 100 and 1000 completed trials stored: the claim transaction
(lock, stale check, reading the trials, inserting the trial and its lease) without and with
the proposal made inside it, and the fenced write that closes the trial.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import datetime as dt
import heapq
import itertools
import math
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks._table import print_table

REPO = Path(__file__).resolve().parents[1]
CAMPAIGN = """\
name: bench-multi-{workers}
tentacle: {{material: dragonskin}}
rig:
  port: "sim://dragonskin?seed=3&realtime=1"
  sample_rate_hz: 500
search_space:
  frequency: {{min: 0.3, max: 0.8, unit: ratio}}
  amplitude_deg: {{values: [10, 20, 30]}}
objective: {{metric: twi, direction: maximize}}
optimiser: {{acquisition: ei_plus, exploration_ratio: 0.8, initial_design: 3, seed: 5}}
protocol: {protocol}
budget: {{max_trials: {trials}, max_concurrent: 3}}
failure_budget: {{max_consecutive: 4, max_total: 12, retries: 2}}
database: "sqlite:///{db}"
"""
# The trial's protocol: the lab campaign's own (campaigns/dragonskin.yaml: settle 2 s, 2 + 10
# cycles, rest 5 s; 12 to 19 s a trial here), or a short one (1 + N cycles, no waits).
LAB_CAMPAIGN = REPO / "campaigns" / "dragonskin.yaml"


def protocol_text(kind: str, cycles: int) -> str:
    """The campaign's ``protocol:`` block as one line of YAML flow."""
    if kind == "short":
        return (
            f"{{tare: true, settle_s: 0, warmup_cycles: 1, measured_cycles: {cycles}, rest_s: 0}}"
        )
    import json

    import yaml

    lab = yaml.safe_load(LAB_CAMPAIGN.read_text(encoding="utf-8"))["protocol"]
    return json.dumps(lab)  # JSON is YAML flow


TOLERANCE = 0.02
CYCLES = (1, 4)  # warm-up, measured: the trial's duration in the efficiency simulation


# ----------------------------------------------------------------------------- throughput


@dataclasses.dataclass(frozen=True)
class Run:
    """One throughput run: the processes' wall time and the campaign's own span."""

    wall_s: float  # the first process started to the last one exited
    startup_s: float  # the first process started to the first trial started
    span_s: float  # the first trial started to the last trial finished
    busy_s: float  # the trials' durations summed (what the rigs spent measuring)


def _run_workers(folder: Path, n: int, trials: int, protocol: str, url: str | None) -> Run:
    db = folder / f"w{n}.db"
    path = folder / f"w{n}.yaml"
    path.write_text(CAMPAIGN.format(workers=n, trials=trials, protocol=protocol, db=db))
    env = dict(os.environ, PYTHONPATH=str(REPO))
    where = ["--db", url] if url is not None else []
    t0_epoch, t0 = time.time(), time.perf_counter()
    procs = [
        subprocess.Popen(
            [sys.executable, "-m", "orchestrator", "run", str(path), "--worker", f"rig{i}", *where],
            cwd=folder,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in range(n)
    ]
    for p in procs:
        _, err = p.communicate(timeout=1800)
        if p.returncode != 0:
            raise RuntimeError(f"a worker failed ({p.returncode}): {err[-2000:]}")
    wall = time.perf_counter() - t0
    return _spans(url or f"sqlite:///{db}", f"bench-multi-{n}", t0_epoch, wall)


def _spans(url: str, name: str, t0_epoch: float, wall: float) -> Run:
    """The campaign's span from its trials' stored times (UTC, naive in the store)."""
    from orchestrator.store import Store

    with Store.open(url, readonly=True) as store:
        record = store.get_campaign(name)
        assert record is not None
        trials = [t for t in store.trials(record.id) if t.status == "completed"]

    def epoch(t: dt.datetime) -> float:
        return t.replace(tzinfo=dt.UTC).timestamp()

    starts = [epoch(t.started_at) for t in trials if t.started_at is not None]
    ends = [epoch(t.finished_at) for t in trials if t.finished_at is not None]
    busy = sum(
        epoch(t.finished_at) - epoch(t.started_at)
        for t in trials
        if t.started_at is not None and t.finished_at is not None
    )
    return Run(wall, min(starts) - t0_epoch, max(ends) - min(starts), busy)


def throughput(trials: int, kind: str, cycles: int, backend: str, url: str | None) -> None:
    protocol = protocol_text(kind, cycles)
    with tempfile.TemporaryDirectory() as tmp:
        if backend == "sqlite":
            one = _run_workers(Path(tmp), 1, trials, protocol, None)
            three = _run_workers(Path(tmp), 3, trials, protocol, None)
        else:
            with _postgres(url, fresh=True) as new_db:
                one = _run_workers(Path(tmp), 1, trials, protocol, new_db())
                three = _run_workers(Path(tmp), 3, trials, protocol, new_db())
    print(
        "wall: first process started to last exited; start: to the first trial's start; "
        "span: first trial's start to last trial's end; busy: the trials' durations summed"
    )
    print_table(
        f"Throughput: {trials} real-time trials on one campaign ({backend}, one computer, "
        f"protocol {protocol})",
        ["workers", "wall s", "start s", "span s", "busy s", "wall/1", "span/1", "goal"],
        [
            [1, one.wall_s, one.startup_s, one.span_s, one.busy_s, 1.0, 1.0, ""],
            [
                3,
                three.wall_s,
                three.startup_s,
                three.span_s,
                three.busy_s,
                three.wall_s / one.wall_s,
                three.span_s / one.span_s,
                "<= 0.4",
            ],
        ],
    )


# ----------------------------------------------------------------------------- efficiency


def _duration_s(f_hz: float) -> float:
    return sum(CYCLES) / f_hz


def trials_to_target_async(
    space: object, fn: object, target: float, seed: int, budget: int, workers: int
) -> int:
    """Claim order of the first trial within the target, ``workers`` trials at a time."""
    from orchestrator.optimiser import Observation, Proposer, SearchExhausted

    prop = Proposer(space, acquisition="ei_plus", seed=seed)  # type: ignore[arg-type]
    history: list[Observation] = []
    running: list[tuple[float, int, object, float]] = []  # (ends, claim no, setting, value)
    warm = None
    clock = 0.0
    for claim in range(1, budget + 1):
        if len(running) >= workers:  # wait for the next trial to end
            clock, _, s, v = heapq.heappop(running)
            history.append(Observation(s.frequency_hz, s.amplitude_deg, v))  # type: ignore[attr-defined]
        pending = [r[2] for r in running]
        try:
            p = prop.propose(history, warm, pending)  # type: ignore[arg-type]
        except SearchExhausted:
            return budget + 1
        warm = p.hyperparameters or warm
        value = fn(p.setting.frequency_hz, p.setting.amplitude_deg)  # type: ignore[operator]
        if value >= target:
            return claim
        heapq.heappush(
            running, (clock + _duration_s(p.setting.frequency_hz), claim, p.setting, value)
        )
    return budget + 1


def _ratio_interval(one: list[int], three: list[int], draws: int = 4000) -> tuple[float, float]:
    """A 95 % percentile-bootstrap interval of median(three) / median(one): a median over
    a few dozen seeds moves by a trial or two, which is the size of the goal's margin."""
    rng = np.random.default_rng(0)
    a = rng.choice(np.asarray(one), (draws, len(one)))
    b = rng.choice(np.asarray(three), (draws, len(three)))
    ratio = np.median(b, axis=1) / np.median(a, axis=1)
    return float(np.quantile(ratio, 0.025)), float(np.quantile(ratio, 0.975))


def efficiency(seeds: int, budget: int) -> None:
    from benchmarks.bench_optimiser import best_value, paper_space, twin_landscape

    space = paper_space()
    twin = twin_landscape()
    best = best_value(space, twin)
    target = best - TOLERANCE * abs(best)
    rows = []
    medians: dict[int, float] = {}
    all_runs: dict[int, list[int]] = {}
    for workers in (1, 3):
        t0 = time.perf_counter()
        runs = [
            trials_to_target_async(space, twin, target, seed, budget, workers)
            for seed in range(seeds)
        ]
        medians[workers] = float(np.median(runs))
        all_runs[workers] = runs
        print(f"  {workers} worker(s): {runs} ({time.perf_counter() - t0:.0f} s)", flush=True)
        rows.append([workers, f"{medians[workers]:g}", f"{len(runs)} seeds"])
    lo, hi = _ratio_interval(all_runs[1], all_runs[3])
    rows[1].append(f"{medians[3] / medians[1]:.2f}x [{lo:.2f}, {hi:.2f}] (goal <= 1.3x)")
    rows[0].append("1x")
    rows[1][2] += f", mean {np.mean(all_runs[3]):.2f}"
    rows[0][2] += f", mean {np.mean(all_runs[1]):.2f}"
    print_table(
        f"Trials to come within {TOLERANCE:.0%} of the twin's best TWI ({best:.4g}), median of "
        f"{seeds} seeds, budget {budget}",
        ["workers", "median trials", "runs", "vs sequential [95 % bootstrap]"],
        rows,
    )


# ----------------------------------------------------------------------------- overhead


@contextlib.contextmanager
def _postgres(url: str | None, fresh: bool = False) -> Iterator[Any]:
    """A database URL (``fresh``: a function giving a new empty database each call)."""
    if url is not None:
        yield (lambda: url) if fresh else url
        return
    sys.path.insert(0, str(REPO))
    from tests.postgres_support import running_server

    with running_server() as server:
        yield (lambda: server.new_database("bench")) if fresh else server.new_database("bench")


def _campaign_config(trials: int) -> object:
    from orchestrator.config import parse_campaign

    text = CAMPAIGN.format(
        workers=1, trials=trials + 100, protocol=protocol_text("short", 4), db="unused.db"
    )
    return parse_campaign(text, "bench")


def _prefill(store: object, campaign_id: int, n: int, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    for i in range(n):
        f = float(rng.uniform(1.0, 2.5))
        a = float(rng.choice([10.0, 20.0, 30.0]))
        tid = store.begin_trial(
            campaign_id, i, f, a, None, {"phase": "initial", "acquisition": "ei_plus"}
        )  # type: ignore[attr-defined]
        twi = math.exp(-((f - 1.8) ** 2) - ((a - 20) / 15) ** 2) + float(rng.normal(0, 0.01))
        store.finish_trial(tid, "completed", objective=twi, scores={"twi": twi})  # type: ignore[attr-defined]


def _next_slot(n: int) -> object:
    """A choose that proposes nothing: the claim's own cost (lock, read, insert)."""
    from orchestrator.store.claims import NewTrial

    slots = itertools.count(n)

    def choose(_trials: object, _running: object) -> NewTrial:
        return NewTrial(next(slots), 1.5, 20.0, None, 0.0, {"phase": "initial"})

    return choose


def overhead(sizes: list[int], url: str | None, repeat: int = 5) -> None:
    from orchestrator.campaign.runner import build_proposer
    from orchestrator.campaign.worker_choice import Chooser
    from orchestrator.store import Store
    from orchestrator.store.claims import WorkerInfo
    from orchestrator.store.coordination import Coordinator

    rows = []
    with _postgres(url) as db, Store.open(db) as store:
        for n in sizes:
            config = _campaign_config(n)
            record = store.create_campaign(f"overhead-{n}", "name: x\n", "h", "0")
            _prefill(store, record.id, n)
            worker = Coordinator(store, record.id, WorkerInfo("bench"))
            worker.join()
            chooser = Chooser(config, build_proposer(config))  # type: ignore[arg-type]
            fixed = _next_slot(10**6)  # slots of their own, out of the proposer's way
            times: dict[str, list[float]] = {"claim": [], "claim+propose": [], "write": []}
            for _ in range(repeat):
                for label, choose in (("claim", fixed), ("claim+propose", chooser)):
                    t0 = time.perf_counter()
                    got = worker.claim(choose)
                    times[label].append(time.perf_counter() - t0)
                    t0 = time.perf_counter()
                    tid = got.trial_id  # type: ignore[union-attr]
                    store.finish_trial(tid, "completed", objective=0.5, scores={"twi": 0.5})
                    worker.finished()
                    times["write"].append(time.perf_counter() - t0)
            med = {k: float(np.median(v)) * 1000 for k, v in times.items()}
            rows.append([n, med["claim"], med["claim+propose"], med["write"]])
    print_table(
        f"Coordination per trial on PostgreSQL, ms (median of {repeat})",
        ["trials stored", "claim", "claim + propose", "fenced write + release"],
        rows,
    )


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=("throughput", "efficiency", "overhead"))
    ap.add_argument("--trials", type=int, default=12)
    ap.add_argument(
        "--protocol",
        choices=("lab", "short"),
        default="lab",
        help="the trial protocol: the lab campaign's (campaigns/dragonskin.yaml) or short",
    )
    ap.add_argument("--cycles", type=int, default=3, help="measured cycles, --protocol short")
    ap.add_argument("--seeds", type=int, default=40)
    ap.add_argument("--budget", type=int, default=30)
    ap.add_argument("--sizes", default="100,1000")
    ap.add_argument("--postgres", help="a PostgreSQL URL (default: a throwaway server)")
    ap.add_argument("--backend", choices=("sqlite", "postgresql"), default="sqlite")
    args = ap.parse_args(
        argv if argv is not None else sys.argv[1:] if __name__ == "__main__" else []
    )
    if args.only in (None, "throughput"):
        throughput(args.trials, args.protocol, args.cycles, args.backend, args.postgres)
    if args.only in (None, "efficiency"):
        efficiency(args.seeds, args.budget)
    if args.only in (None, "overhead"):
        overhead([int(s) for s in args.sizes.split(",")], args.postgres)


if __name__ == "__main__":
    main()
