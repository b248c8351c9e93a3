"""How much lost data the shape estimate bears: TWI and tip-deflection error vs loss.

The question behind the validity rule of a recording (docs/protocol.md, "What counts as a
valid recording"): a noisy link loses frames (bad CRC, drops); the driver keeps the samples
that arrived with their device timestamps, and the estimator bridges the gaps on the way to
its 100 Hz clock. How many lost samples, and how long a gap, can a trial lose before its
scores move?

Method. Clean recordings of a grid of settings (f/f0 0.1 .. 1.2 at 10, 20, 30 deg, the
dry run's protocol: 2 warm-up + 6 measured cycles) are taken through the real driver on the
twin (``sim://dragonskin?seed=1``, 1 kHz), so each carries the twin's ground truth. Samples
are then removed from them by pattern, exactly as the driver would leave a recording whose
frames were lost (the sample is absent, its timestamp too):

- *scattered*: every sample lost independently with probability p (what CRC failures and
  drops do: mostly single-sample gaps);
- *bursts*: 2% of the samples lost in gaps of exactly L samples (L ms at 1 kHz), at random
  places: the longest gap at a fixed fraction.
- the issue's link, ``garbage=0.001&drop=0.002``, recorded through the simulated port.

Each recording is estimated with the shipped frozen estimator and scored as a campaign
scores it. Reported: the error against the twin's truth (what matters), and the change
against the same trial's clean estimate (what the loss did). The estimator's own gap limit
(20 samples) is lifted for the study so the long gaps can be measured.

Run (about 1-2 minutes on one core):

    nice -n 10 .venv/bin/python -m benchmarks.recording_loss_study [--repeats 3]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
from pathlib import Path

import numpy as np

import estimators.resampling as resampling
from benchmarks._table import print_table
from drivers.calibration import LoadCellCalibration, RigCalibration
from drivers.recording import Recording
from drivers.rig import RigSettings, SerialRig
from drivers.sim.twin import Twin
from drivers.waveform import Waveform
from estimators.estimator import FrozenEstimator
from estimators.metrics import score_trial

FROZEN = Path(resampling.__file__).parent / "frozen"
RATE_HZ = 1000
SEED = 1
F0_HZ = 3.2
RATIOS = (0.1, 0.4, 0.8, 1.2)
AMPLITUDES_DEG = (10.0, 20.0, 30.0)
SCATTERED = (0.0, 0.01, 0.02, 0.03, 0.05, 0.1, 0.2, 0.3)
BURSTS = (1, 2, 5, 10, 20, 50, 100)  # samples (= ms at 1 kHz)
BURST_FRACTION = 0.02


def _rig(query: str = "") -> SerialRig:
    twin_offset = Twin.from_preset("dragonskin", seed=SEED).load_offset_counts
    cal = RigCalibration(load=LoadCellCalibration(offset_counts=twin_offset))
    settings = RigSettings(sample_rate_hz=RATE_HZ, max_dropped_fraction=0.99)
    return SerialRig(f"sim://dragonskin?seed={SEED}{query}", cal, settings=settings)


def _waves() -> list[Waveform]:
    return [
        Waveform(r * F0_HZ, math.radians(a), 0.0, warmup_cycles=2, measured_cycles=6)
        for r in RATIOS
        for a in AMPLITUDES_DEG
    ]


def _without(rec: Recording, lost: np.ndarray) -> Recording:
    keep = ~lost
    return dataclasses.replace(
        rec,
        t_s=rec.t_s[keep],
        commanded_angle_rad=rec.commanded_angle_rad[keep],
        measured_angle_rad=rec.measured_angle_rad[keep],
        pressure_kpa=rec.pressure_kpa[keep],
        thrust_n=rec.thrust_n[keep],
        pressure_counts=rec.pressure_counts[keep],
        load_counts=rec.load_counts[keep],
    )


def _scattered(n: int, p: float, rng: np.random.Generator) -> np.ndarray:
    lost = rng.random(n) < p
    lost[0] = lost[-1] = False  # the ends are not gaps (and the driver keeps t0)
    return lost


def _bursts(n: int, length: int, rng: np.random.Generator) -> np.ndarray:
    count = max(1, round(BURST_FRACTION * n / length))
    lost = np.zeros(n, dtype=bool)
    slots = rng.choice(np.arange(1, (n - 1) // (length + 1)), size=count, replace=False)
    for s in slots:  # non-overlapping, separated by at least one kept sample
        lost[s * (length + 1) : s * (length + 1) + length] = True
    return lost


def longest_gap(t_s: np.ndarray, rate_hz: float) -> int:
    """The longest run of consecutive lost samples in a recording with timestamps."""
    steps = np.rint(np.diff(t_s) * rate_hz).astype(np.int64)
    return int(steps.max() - 1) if steps.size else 0


def _scores(est: FrozenEstimator, rec: Recording) -> tuple[float, float]:
    shape = est.estimate(rec)
    w = rec.waveform
    s = score_trial(
        shape, rec.t_s, rec.thrust_n, w.frequency_hz, w.warmup_cycles, w.measured_cycles
    )
    return float(s.twi), math.degrees(float(s.tip_deflection_rad))


@dataclasses.dataclass
class _Row:
    lost: list[float] = dataclasses.field(default_factory=list)
    gap: list[int] = dataclasses.field(default_factory=list)
    twi_err: list[float] = dataclasses.field(default_factory=list)
    twi_change: list[float] = dataclasses.field(default_factory=list)
    tip_err: list[float] = dataclasses.field(default_factory=list)
    tip_change: list[float] = dataclasses.field(default_factory=list)

    def add(self, rec: Recording, n: int, got: tuple, clean: tuple, truth: tuple) -> None:
        self.lost.append(1.0 - rec.t_s.shape[0] / n)
        self.gap.append(longest_gap(rec.t_s, RATE_HZ))
        self.twi_err.append(abs(got[0] - truth[0]))
        self.twi_change.append(abs(got[0] - clean[0]))
        self.tip_err.append(abs(got[1] - truth[1]))
        self.tip_change.append(abs(got[1] - clean[1]))

    def cells(self, label: str) -> list[object]:
        return [
            label,
            f"{100 * np.mean(self.lost):.2f}",
            f"{np.max(self.gap)}",
            f"{np.median(self.twi_err):.3f} / {np.max(self.twi_err):.3f}",
            f"{np.max(self.twi_change):.4f}",
            f"{np.median(self.tip_err):.2f} / {np.max(self.tip_err):.2f}",
            f"{np.max(self.tip_change):.3f}",
        ]


COLUMNS = (
    "pattern",
    "lost %",
    "longest gap (samples = ms)",
    "TWI err vs truth median / max",
    "TWI change vs clean max",
    "tip err vs truth deg median / max",
    "tip change vs clean deg max",
)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=3, help="random patterns per trial")
    args = parser.parse_args(argv)
    # Lift the estimator's own gap limit so the long gaps can be measured at all.
    resampling._MAX_GAP_SAMPLES = 10**9
    t_start = time.perf_counter()
    est = FrozenEstimator.load(FROZEN / "dragonskin-affine.safetensors")
    waves = _waves()
    with _rig() as rig:
        clean_recs = [rig.run(w, trial_index=i) for i, w in enumerate(waves)]
    with _rig("&garbage=0.001&drop=0.002") as rig:
        noisy_recs = [rig.run(w, trial_index=i) for i, w in enumerate(waves)]
    rows: dict[str, _Row] = {}
    rng = np.random.default_rng(2026)
    for rec, noisy in zip(clean_recs, noisy_recs, strict=True):
        assert rec.truth is not None and rec.quality.valid, rec.quality.reasons
        n = rec.t_s.shape[0]
        truth = (rec.truth.twi, math.degrees(rec.truth.tip_deflection_rad))
        clean = _scores(est, rec)
        for p in SCATTERED:
            for _ in range(args.repeats if p else 1):
                lossy = _without(rec, _scattered(n, p, rng))
                row = rows.setdefault(f"scattered p={p:g}", _Row())
                row.add(lossy, n, _scores(est, lossy), clean, truth)
        for length in BURSTS:
            for _ in range(args.repeats):
                lossy = _without(rec, _bursts(n, length, rng))
                row = rows.setdefault(f"2% in gaps of {length}", _Row())
                row.add(lossy, n, _scores(est, lossy), clean, truth)
        rows.setdefault("link garbage=0.001&drop=0.002", _Row()).add(
            noisy, noisy.quality.frames_expected, _scores(est, noisy), clean, truth
        )
    print_table(
        f"Estimate vs loss: {len(waves)} settings (f/f0 {RATIOS}, A {AMPLITUDES_DEG} deg), "
        f"{args.repeats} patterns each, dragonskin-affine, {RATE_HZ} Hz",
        COLUMNS,
        [row.cells(label) for label, row in rows.items()],
    )
    print(f"wall {time.perf_counter() - t_start:.0f} s")


if __name__ == "__main__":
    main()
