"""Host overhead of the campaign loop per trial, against the number of trials; demo wall time.

*Host overhead* is everything a trial costs besides its own physical time in the tank:
proposing (GP fit and acquisition search), estimating the shape, scoring, storing (one
transaction with the blobs) and the loop's own bookkeeping. It is measured as each trial's
wall time minus the time spent inside the rig's steps (tare, settle, wave, park), which on
hardware is the tank's time and on the simulator is the twin's computation. Goal: <= 2% of
a 30 s trial (0.6 s) at every campaign size up to 200 trials.

Run: ``.venv/bin/python -m benchmarks.bench_campaign`` (``BENCH_CAMPAIGN_TRIALS=N`` for a
shorter run; ``BENCH_CAMPAIGN_DEMO=0`` skips the demo timing).
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks._table import print_table

REPO = Path(__file__).resolve().parents[1]
TRIAL_S = 30.0  # the reference trial length the goal is stated for
GOAL_FRACTION = 0.02

CAMPAIGN = """\
name: bench
tentacle: {{material: dragonskin}}
rig: {{port: "sim://dragonskin?seed=11", sample_rate_hz: 500}}
search_space:
  frequency: {{min: 0.1, max: 1.5, unit: ratio}}
  amplitude_deg: {{values: [10, 20, 30]}}
optimiser: {{acquisition: ei_plus, exploration_ratio: 0.8, initial_design: 4, seed: 0}}
protocol: {{tare: true, settle_s: 0, warmup_cycles: 2, measured_cycles: 6, rest_s: 0}}
budget: {{max_trials: {trials}}}
failure_budget: {{max_consecutive: 10, max_total: 1000, retries: 1}}
database: "sqlite:///{db}"
"""


def run_loop(trials: int) -> list[object]:
    """A real campaign on the simulated rig; returns the runner's per-trial timings."""
    from orchestrator.campaign.runner import run_file
    from orchestrator.console.display import CampaignDisplay

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.yaml"
        path.write_text(CAMPAIGN.format(trials=trials, db=Path(tmp) / "b.db"), encoding="utf-8")
        with open(os.devnull, "w") as sink:
            outcome = run_file(path, display=CampaignDisplay(stream=sink, live=False))
    return list(outcome.timings)


def overhead_table(timings: list[object]) -> None:
    # Trial 1 includes the one-off start-up (port handshake, first inference, JIT warm-up).
    marks = [n for n in (1, 10, 25, 50, 100, 150, 200) if n <= len(timings)]
    rows = []
    for n in marks:
        # The trials around the n-th (a window of 5) so one noisy trial does not decide.
        window = timings[max(0, n - 3) : n + 2]
        host = statistics.median(t.host_s for t in window)  # type: ignore[attr-defined]
        # The loop's own share: everything not in a named phase (history read-back, plan,
        # begin_trial, bookkeeping; on trial 1 also opening the port).
        loop = statistics.median(
            t.host_s - t.propose_s - t.estimate_s - t.score_s - t.store_s  # type: ignore[attr-defined]
            for t in window
        )
        rows.append(
            (
                n,
                statistics.median(t.propose_s for t in window),  # type: ignore[attr-defined]
                statistics.median(t.estimate_s for t in window),  # type: ignore[attr-defined]
                statistics.median(t.score_s for t in window),  # type: ignore[attr-defined]
                statistics.median(t.store_s for t in window),  # type: ignore[attr-defined]
                loop,
                host,
                f"{100 * host / TRIAL_S:.1f}%",
                "yes" if host <= GOAL_FRACTION * TRIAL_S else "NO",
            )
        )
    print_table(
        "campaign host overhead per trial (s, median of 5 trials around trial n)",
        ["n", "propose", "estim.", "score", "store", "loop", "host", "/30 s", "<=2%"],
        rows,
    )


def demo_wall_time() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        proc = subprocess.run(  # our own program, fixed arguments
            [sys.executable, "-m", "orchestrator", "demo", "--out", tmp],
            cwd=REPO,
            capture_output=True,
            text=True,
            check=False,
        )
        wall = time.perf_counter() - t0
    print_table(
        "tentacle demo (dry-run.yaml, 16 trials on the simulated rig, plots)",
        ["wall s", "exit status"],
        [(wall, proc.returncode)],
    )
    if proc.returncode:
        print(proc.stderr[-2000:])


def main() -> None:
    trials = int(os.environ.get("BENCH_CAMPAIGN_TRIALS", "200"))
    t0 = time.perf_counter()
    timings = run_loop(trials)
    print(f"{len(timings)} trials in {time.perf_counter() - t0:.1f} s wall")
    overhead_table(timings)
    if os.environ.get("BENCH_CAMPAIGN_DEMO", "1") != "0":
        demo_wall_time()


if __name__ == "__main__":
    main()
