"""Rebuild a shipped estimator from seeded twin data: datasets, training, Table I.

``tentacle estimator reproduce --material dragonskin --model affine`` (or ``make
estimators`` for all four) writes the twin's training and held-out test recordings with fixed
seeds, trains with the paper's recipe, scores Table I on the test recordings and freezes the
checkpoint with all of that, and the twin's git commit, in its metadata. It lives in
``orchestrator`` because it joins ``drivers`` (the twin) and ``estimators``, which must not
import each other.
"""

from __future__ import annotations

import subprocess
from pathlib import Path
from typing import Any

# Fixed seeds: training and test recordings never share one.
TRAIN_SEEDS = (101,)
TEST_SEEDS = (201, 202)
TRAIN_DURATION_S = 100.0  # the paper's training run
TEST_DURATION_S = 40.0  # the paper's test run


def twin_commit() -> dict[str, Any]:
    """The last git commit that touched drivers/sim, and whether it has local edits."""
    root = Path(__file__).resolve().parent.parent
    try:
        commit = subprocess.run(
            ["git", "log", "-1", "--format=%H", "--", "drivers/sim"],
            cwd=root,
            capture_output=True,
            text=True,
            check=True,
            timeout=10,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--", "drivers/sim"],
            cwd=root,
            capture_output=True,
            text=True,
            check=True,
            timeout=10,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return {"twin_commit": "unknown", "twin_dirty": None}
    return {"twin_commit": commit or "unknown", "twin_dirty": bool(dirty)}


def make_datasets(material: str, data_dir: Path) -> tuple[list[Any], list[Any]]:
    """The twin's training and test recordings for ``material``, also written to data_dir."""
    from drivers.sim.dataset import make_training_dataset

    from estimators.dataset import save_dataset

    data_dir.mkdir(parents=True, exist_ok=True)
    train, test = [], []
    for seeds, duration, out, kind in (
        (TRAIN_SEEDS, TRAIN_DURATION_S, train, "train"),
        (TEST_SEEDS, TEST_DURATION_S, test, "test"),
    ):
        for seed in seeds:
            ds = make_training_dataset(material, duration, seed)
            save_dataset(ds, data_dir / f"{material}-{kind}-seed{seed}.npz")
            out.append(ds)
    return train, test


def reproduce(
    material: str,
    model: str,
    out_dir: Path,
    data_dir: Path,
    *,
    progress: bool = True,
    config_overrides: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Datasets, training, Table I, checkpoint. Returns a summary (also in the checkpoint)."""
    from estimators.evaluation import table_one
    from estimators.training import TrainingConfig, train_estimator

    train, test = make_datasets(material, data_dir)
    config = TrainingConfig(model=model, **(config_overrides or {}))
    provenance = {
        **twin_commit(),
        "train_seeds": list(TRAIN_SEEDS),
        "test_seeds": list(TEST_SEEDS),
        "command": f"tentacle estimator reproduce --material {material} --model {model}",
    }
    result = train_estimator(train, config, progress=progress, provenance=provenance)
    row = table_one(result.estimator, test).to_dict()
    est = result.estimator.with_training_info(
        {
            "test_table": row,
            "test_datasets": [d.content_hash() for d in test],
        }
    )
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{material}-{model}.safetensors"
    digest = est.save(path)
    return {
        "checkpoint": str(path),
        "content_hash": digest,
        "size_bytes": path.stat().st_size,
        "final_loss": result.epoch_losses[-1],
        "table": row,
        **provenance,
    }
