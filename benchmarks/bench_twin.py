"""Speed of the digital twin: times real time for a 10 s trial at 1 kHz on one core.

Goal: the mechanics (servo + chain) at >= 50x real time. Also reported: the whole trial
with sensors and ground truth (the camera-rate fits and the truth metrics cost more than the
mechanics), and the numba kernels' first-call compile time, measured in a fresh process
with an empty cache (cache=True keeps it out of every later run).

    .venv/bin/python -m benchmarks.bench_twin
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from benchmarks._table import best_of, print_table
from drivers.sim.twin import Twin
from drivers.waveform import Waveform

TRIAL_S = 10.0
RATE_HZ = 1000.0

_COMPILE_PROBE = """
import time, numpy as np
t0 = time.perf_counter()
from drivers.sim.twin import Twin
twin = Twin.from_preset("dragonskin")
twin.simulate(np.zeros(20), 1000.0)
print(time.perf_counter() - t0)
"""


def _compile_seconds() -> float:
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache, "OMP_NUM_THREADS": "1"}
        out = subprocess.run(
            [sys.executable, "-c", _COMPILE_PROBE],
            env=env,
            capture_output=True,
            text=True,
            check=True,
        )
    return float(out.stdout.strip().splitlines()[-1])


def main() -> None:
    rows: list[list[object]] = []
    for material in ("dragonskin", "ecoflex"):
        twin = Twin.from_preset(material, seed=1)
        f0 = twin.params.f0_hz
        wave = Waveform(0.4 * f0, math.radians(20.0), warmup_cycles=0, measured_cycles=1)
        n = round(TRIAL_S * RATE_HZ)
        cmd = wave.angle(np.arange(n) / RATE_HZ)
        twin.simulate(cmd[:50], RATE_HZ)  # load the compiled kernels
        mech = best_of(lambda twin=twin, cmd=cmd: twin.simulate(cmd, RATE_HZ), repeat=5)
        # CPU time of this single-threaded process: what one core delivers even while other
        # processes share the machine (wall time also counts their turns).
        cpu = float("inf")
        for _ in range(5):
            c0 = time.process_time()
            twin.simulate(cmd, RATE_HZ)
            cpu = min(cpu, time.process_time() - c0)
        cycles = max(1, round(TRIAL_S * wave.frequency_hz))
        trial_wave = Waveform(wave.frequency_hz, wave.amplitude_rad, 2, cycles - 2)
        twin.run_waveform(Waveform(wave.frequency_hz, wave.amplitude_rad, 0, 1), RATE_HZ)
        t0 = time.perf_counter()
        twin.run_waveform(trial_wave, RATE_HZ)
        full = time.perf_counter() - t0
        rows.append(
            [
                material,
                twin.params.n_links,
                twin.substeps(RATE_HZ),
                mech,
                TRIAL_S / mech,
                TRIAL_S / cpu,
                trial_wave.duration_s / full,
            ]
        )
    print_table(
        f"twin speed, {TRIAL_S:g} s trial at {RATE_HZ:g} Hz, one core (goal: mechanics >= 50x)",
        [
            "preset",
            "links",
            "RK4 substeps/sample",
            "mechanics, wall (s)",
            "x real time, wall",
            "x real time, CPU",
            "x real time, full trial (wall)",
        ],
        rows,
    )
    print_table(
        "numba first-call compile (fresh process, empty cache)",
        ["kernels", "seconds"],
        [["servo + chain", _compile_seconds()]],
    )


if __name__ == "__main__":
    main()
