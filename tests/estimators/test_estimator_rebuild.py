"""The rebuild of a shipped checkpoint, joined as the command joins it: twin data, training,
Table I and the twin's sweep, frozen together (a short recipe: one epoch on short data)."""

from __future__ import annotations

from pathlib import Path

import pytest

from drivers.sim.dataset import make_training_dataset
from drivers.sim.estimator_data import shipped_recipe
from drivers.sim.estimator_sweep import sweep_check
from estimators.estimator import FrozenEstimator
from estimators.recipes import ESTIMATOR_DATA_TWIN, TEST_SEEDS, TRAIN_SEEDS
from estimators.reproduce import reproduce_provenance, train_and_freeze


@pytest.mark.slow
def test_train_and_freeze_stores_table_one_and_the_sweep(tmp_path: Path) -> None:
    train = [make_training_dataset("dragonskin", 12.0, TRAIN_SEEDS[0], kind="train")]
    test = [make_training_dataset("dragonskin", 8.0, TEST_SEEDS[0], kind="test")]
    recipe = {**shipped_recipe("dragonskin"), "epochs": 1}
    provenance = reproduce_provenance("dragonskin", "affine", {"twin_commit": "abc"})
    summary = train_and_freeze(
        "dragonskin",
        "affine",
        train,
        test,
        tmp_path,
        recipe=recipe,
        provenance=provenance,
        sweep=lambda est: sweep_check(
            est, "dragonskin", ratios=(1.0,), amplitudes_deg=(20.0,), extra=()
        ),
        progress=False,
    )
    path = tmp_path / "dragonskin-affine.safetensors"
    assert summary["checkpoint"] == str(path)
    est = FrozenEstimator.load(path)  # a genuine checkpoint: its hash verifies
    assert summary["content_hash"] == est.content_hash
    training = est.metadata["training"]
    assert training["test_datasets"] == [test[0].content_hash()]
    assert training["test_table"] == summary["table"]
    assert [(r["ratio"], r["amplitude_deg"]) for r in training["sweep_check"]["rows"]] == [
        (1.0, 20.0)
    ]
    assert summary["sweep"]["n_settings"] == 1
    assert training["provenance"]["command"] == (
        "tentacle estimator reproduce --material dragonskin --model affine"
    )
    assert training["provenance"]["data_twin_overrides"] == ESTIMATOR_DATA_TWIN
    assert {k: training["recipe"][k] for k in recipe} == recipe
