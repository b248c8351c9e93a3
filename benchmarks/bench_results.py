"""Results database: CLI start-up, query and write costs.

- ``tentacle results list`` end to end in a fresh interpreter (goal <= 0.5 s), and the bare
  interpreter start for reference, so the number that is ours is visible;
- ``results show --json`` on a campaign of 200 trials;
- ``Store.finish_trial`` for a 30 s trial at 1 kHz (recording, shape and truth blobs in one
  transaction), and the database bytes it adds.

Run: ``.venv/bin/python -m benchmarks.bench_results``.
"""

from __future__ import annotations

import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks._table import best_of, print_table
from drivers.recording import GroundTruth, Recording
from drivers.waveform import Waveform
from orchestrator.store import Store

ROOT = Path(__file__).resolve().parent.parent
GOAL_LIST_S = 0.5


def _recording(duration_s: float, rate_hz: float, seed: int) -> Recording:
    rng = np.random.default_rng(seed)
    wave = Waveform(1.3, math.radians(20), warmup_cycles=2, measured_cycles=37)
    n = int(duration_s * rate_hz)
    t = np.arange(n) / rate_hz
    m = int(duration_s * 60)
    truth = GroundTruth(
        t_s=np.arange(m) / 60.0,
        q=rng.normal(size=(m, 2)),
        poly_c=rng.normal(size=(m, 3)),
        base_angle_rad=rng.normal(size=m),
        twi=0.5,
        tip_deflection_rad=0.2,
        thrust_mean_n=0.03,
    )
    return Recording(
        t_s=t,
        commanded_angle_rad=wave.angle(t),
        measured_angle_rad=wave.angle(t),
        pressure_kpa=101 + rng.normal(size=(n, 3)),
        thrust_n=rng.normal(size=n),
        pressure_counts=rng.integers(0, 4096, (n, 3)).astype(np.int32),
        load_counts=rng.integers(0, 2**20, n).astype(np.int32),
        sample_rate_hz=rate_hz,
        waveform=wave,
        truth=truth,
    )


class _Shape:
    def __init__(self, n: int) -> None:
        self.t_s = np.arange(n) / 100.0
        self.coords = np.zeros((n, 2))
        self.base_angle_rad = np.zeros(n)
        self.model = "affine"


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "orchestrator", *args]


def _wall(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True)
    return time.perf_counter() - t0


def _cpu(cmd: list[str], repeat: int = 5) -> float:
    """Least user+system CPU seconds of the child over ``repeat`` runs.

    On a shared, loaded machine the wall time mostly measures the queue for a core; the
    child's own CPU time is what start-up actually costs.
    """
    best = float("inf")
    for _ in range(repeat):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        used = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
        best = min(best, used)
    return best


def main() -> None:
    rows: list[list[object]] = []
    with tempfile.TemporaryDirectory() as tmp:
        db = Path(tmp) / "bench.db"
        url = f"sqlite:///{db}"
        rec = _recording(30.0, 1000.0, 0)
        with Store.open(url) as store:
            c = store.create_campaign("bench", "name: bench\n", "0" * 64, "bench")
            times = []
            for i in range(200):
                tid = store.begin_trial(c.id, i, 1.0 + i / 100, 20.0, None, {"phase": "model"})
                t0 = time.perf_counter()
                store.finish_trial(
                    tid,
                    "completed",
                    recording=rec,
                    shape=_Shape(3000),
                    scores={"twi": 0.5, "tip_deflection_rad": 0.1, "thrust_mean_n": 0.02},
                    objective=0.5,
                )
                times.append(time.perf_counter() - t0)
        size_mb = db.stat().st_size / 1e6
        rows.append(
            [
                "finish_trial, 30 s at 1 kHz + shape + truth (median of 200)",
                float(np.median(times)),
                "s",
                "-",
            ]
        )
        rows.append(["database size per trial", size_mb / 200, "MB", "-"])
        commands = [
            ("bare python start (reference)", [sys.executable, "-c", "pass"]),
            (
                "import orchestrator.commands.results",
                [sys.executable, "-c", "import orchestrator.commands.results"],
            ),
            ("tentacle version (the CLI's own floor, reference)", _cli("version")),
            ("tentacle results list --json", _cli("results", "list", "--db", url, "--json")),
            (
                "tentacle results show --json, 200 trials",
                _cli("results", "show", "bench", "--db", url, "--json"),
            ),
        ]
        for label, cmd in commands:
            wall = best_of(lambda cmd=cmd: _wall(cmd), 5)
            cpu = _cpu(cmd)
            goal = "-"
            if "results list" in label:
                goal = (
                    "yes"
                    if wall <= GOAL_LIST_S
                    else f"no (CPU {'<=' if cpu <= GOAL_LIST_S else '>'} goal)"
                )
            rows.append([f"{label}: wall, best of 5", wall, "s", goal])
            rows.append([f"{label}: CPU user+sys, best of 5", cpu, "s", "-"])
    load = os.getloadavg()[0]
    print_table(
        f"Results database (goal: results list <= {GOAL_LIST_S} s); "
        f"load average {load:.1f} on {os.cpu_count()} cores",
        ["measure", "value", "unit", "meets goal"],
        rows,
    )


if __name__ == "__main__":
    main()
