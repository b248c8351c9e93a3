"""Speed of the frozen estimator: inference on 10,000 steps, and one full training run.

``python -m benchmarks.bench_estimator`` (goal: inference on 10,000 estimator steps <= 60 ms
on 2 cores). ``--no-train`` skips the training run (a few minutes on 2 cores); ``--material``
picks the preset whose twin data it trains on (the paper's recipe, default epochs).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from benchmarks._table import best_of, print_table

STEPS = 10_000
GOAL_S = 0.060


def _estimator():  # type: ignore[no-untyped-def]
    """A shipped estimator if there is one, else a freshly initialised one of the same size."""
    from estimators.estimator import FrozenEstimator, shipped_names

    names = shipped_names()
    if names:
        return FrozenEstimator.load(names[0]), names[0]
    from estimators.checkpoint import Checkpoint, content_hash
    from estimators.lstm import Architecture, ShapeLSTM, state_to_numpy
    from estimators.training import TrainingConfig

    cfg = TrainingConfig()
    torch.manual_seed(0)
    arch = Architecture(3, cfg.hidden_size, cfg.fc_size, 2)
    tensors = state_to_numpy(ShapeLSTM(arch))
    meta = {
        "output_model": "affine",
        "outputs": ["q1", "q2"],
        "channels": ["p1", "p2", "p3"],
        "architecture": arch.to_dict(),
        "estimator_rate_hz": cfg.estimator_rate_hz,
        "window_steps": cfg.window_steps,
        "inference_hop_steps": cfg.inference_hop_steps,
        "min_steps": cfg.min_steps,
        "input_centering": "median",
        "normalisation": {
            "input_mean": [0.0] * 3,
            "input_std": [1.0] * 3,
            "output_mean": [0.0] * 2,
            "output_std": [1.0] * 2,
        },
        "training_range_kpa": {"min": [-2.0] * 3, "max": [2.0] * 3},
        "ood_margin": 0.5,
        "median_range_kpa": {"min": [101.0] * 3, "max": [101.6] * 3},
        "ood_offset_kpa": 10.0,
        "format": "tentacle-shape-estimator",
        "version": 1,
    }
    return FrozenEstimator(Checkpoint(tensors, meta, content_hash(tensors, meta))), "untrained"


def bench_inference() -> list[list[object]]:
    from estimators.lstm import predict_sequence

    est, name = _estimator()
    rate = est.sample_rate_hz
    rng = np.random.default_rng(0)
    x = rng.standard_normal((STEPS, 3)).astype(np.float32)
    rows: list[list[object]] = []
    for threads in (1, 2):
        sec = best_of(
            lambda t=threads: predict_sequence(est.model, x, est.window_steps, est.hop_steps, t),
            7,
        )
        rows.append(
            [
                f"network on {STEPS} steps",
                name,
                threads,
                sec * 1e3,
                GOAL_S * 1e3,
                "yes" if sec <= GOAL_S else "NO",
            ]
        )
    # The whole call as a campaign makes it: 1 kHz pressures -> resample -> network (1 thread).
    fs = 1000.0
    n = int(STEPS / rate * fs)
    t = np.arange(n) / fs
    p = 101.3 + 0.5 * np.sin(2 * np.pi * 1.3 * t)[:, None] + rng.normal(0, 0.03, (n, 3))
    full = best_of(lambda: est.predict(t, p, fs, est.channels), 7)
    rows.append(
        [
            f"FrozenEstimator.predict, {n} samples at 1 kHz -> {STEPS} steps",
            name,
            1,
            full * 1e3,
            "-",
            "-",
        ]
    )
    return rows


def bench_training(material: str) -> list[object]:
    from drivers.sim.dataset import make_training_dataset
    from estimators.training import TrainingConfig, train_estimator

    train = [make_training_dataset(material, 100.0, 101)]
    t0 = time.perf_counter()
    result = train_estimator(train, TrainingConfig(), progress=False)
    sec = time.perf_counter() - t0
    epochs = len(result.epoch_losses)
    return [
        f"training, paper recipe ({epochs} epochs, 100 s {material})",
        material,
        1,
        sec * 1e3,
        "-",
        "-",
    ]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--no-train", action="store_true")
    parser.add_argument("--material", default="dragonskin")
    args = parser.parse_args(argv if argv is not None else [])
    rows = bench_inference()
    if not args.no_train:
        rows.append(bench_training(args.material))
    print_table("shape estimator", ["what", "estimator", "threads", "ms", "goal ms", "met"], rows)


if __name__ == "__main__":
    import sys

    main(sys.argv[1:])
