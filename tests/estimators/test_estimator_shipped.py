"""The shipped frozen estimators: small, genuine, and right about a twin trial they never saw."""

from __future__ import annotations

import math

import pytest

from estimators.estimator import FROZEN_DIR, FrozenEstimator
from orchestrator.estimator_reproduce import (
    ESTIMATOR_DATA_TWIN,
    STEADY_RECIPES,
    TIP_DEFLECTION_TOLERANCE,
    TRAIN_SEEDS,
    TWI_TOLERANCE,
    shipped_recipe,
    sweep_check,
)

SHIPPED = ("dragonskin-affine", "ecoflex-affine", "dragonskin-polynomial", "ecoflex-polynomial")


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_checkpoint_is_small_and_genuine(name: str) -> None:
    path = FROZEN_DIR / f"{name}.safetensors"
    assert path.stat().st_size < 300_000
    est = FrozenEstimator.load(name)  # verifies the content hash and rebuilds the network
    material, model = name.split("-")
    assert est.output_model == model and est.metadata["material"] == material
    training = est.metadata["training"]
    assert training["provenance"]["twin_commit"] != "unknown"
    generators = [d["provenance"]["generator"] for d in training["datasets"]]
    # The paper's recipe plus steady triangles over the rig's range (docs/estimator.md).
    assert generators.count("drivers.sim.dataset.make_training_dataset") == len(TRAIN_SEEDS)
    steady = [
        d["provenance"]["recipe"]["name"]
        for d in training["datasets"]
        if d["provenance"]["generator"] == "orchestrator.estimator_reproduce.make_steady_dataset"
    ]
    assert sorted(steady) == sorted(r.name for r in STEADY_RECIPES for _ in r.seeds)
    recipe = shipped_recipe(material)
    assert {k: training["recipe"][k] for k in recipe} == recipe
    # Every training recording came from a twin with the estimator's data drift (the bare
    # OU process, rougher than the preset's thermal drift: docs/estimator.md).
    smoothing = {
        d["provenance"]["twin_params"]["pressure_drift_smoothing_s"] for d in training["datasets"]
    }
    assert smoothing == {ESTIMATOR_DATA_TWIN["pressure_drift_smoothing_s"]}
    assert training["provenance"]["data_twin_overrides"] == ESTIMATOR_DATA_TWIN
    # Held-out test recordings are other seeds than the training ones.
    train_seeds = {d["provenance"]["seed"] for d in training["datasets"]}
    assert not train_seeds & set(training["provenance"]["test_seeds"])


@pytest.mark.slow
@pytest.mark.parametrize("material", ["dragonskin", "ecoflex"])
@pytest.mark.parametrize("ratio", [0.4, 1.0])
def test_twi_from_the_estimated_shape_matches_the_twin(material: str, ratio: float) -> None:
    # A triangular trial on the twin the example campaigns use (seed 1: not a training
    # seed), through the calibration as the rig reads it; the truth is the twin's own.
    # f/f0 = 1.0 is near the twin's TWI maximum, where the metric is most sensitive.
    from drivers.sim.twin import Twin
    from drivers.waveform import Waveform
    from estimators.metrics import score_trial

    twin = Twin.from_preset(material, seed=1)
    wave = Waveform(
        frequency_hz=ratio * twin.params.f0_hz,
        amplitude_rad=math.radians(20.0),
        warmup_cycles=2,
        measured_cycles=4,
    )
    run = twin.run_waveform(wave, 1000.0, trial_index=5)
    rec = twin.recording_of(run)
    shape = FrozenEstimator.load(f"{material}-affine").estimate(rec)
    assert not shape.out_of_distribution
    scores = score_trial(shape, rec.t_s, rec.thrust_n, wave.frequency_hz, 2, 4)
    assert abs(scores.twi - run.truth.twi) <= 0.05
    true_tip = run.truth.tip_deflection_rad
    assert abs(scores.tip_deflection_rad - true_tip) <= 0.05 * true_tip


@pytest.mark.slow
@pytest.mark.parametrize("material", ["dragonskin", "ecoflex"])
def test_the_sweep_from_the_estimated_shape_meets_the_tolerances(material: str) -> None:
    # Issue 5's goal, checked afresh rather than read back from the checkpoint: across the
    # campaigns' search space (f/f0 0.1-1.5 x 10/20/30 deg) and the static sweep's 20 deg up
    # to 2.2 f0, trials on the campaigns' twin (seed 1, not a training seed) scored from the
    # shipped affine estimator against the twin's own noise-free truth, every setting to
    # the goal. The thinnest margin is the tip deflection at f/f0 = 0.1, 10 deg (Dragon Skin
    # -3.7% on average over 12 trials, sd 0.8%: docs/estimator.md, "The slowest corner and
    # the sensors' drift").
    sweep = sweep_check(FrozenEstimator.load(f"{material}-affine"), material)
    assert sweep["n_settings"] == 33
    for row in sweep["rows"]:
        setting = f"f/f0 {row['ratio']}, {row['amplitude_deg']} deg"
        assert not row["out_of_distribution"], setting
        assert row["twi_error"] <= TWI_TOLERANCE, setting
        assert row["tip_deflection_rel_error"] <= TIP_DEFLECTION_TOLERANCE, setting
    # The stored sweep in the checkpoint is the same computation on the same code.
    stored = FrozenEstimator.load(f"{material}-affine").metadata["training"]["sweep_check"]
    assert [r["twi_est"] for r in stored["rows"]] == pytest.approx(
        [r["twi_est"] for r in sweep["rows"]], abs=1e-6
    )
