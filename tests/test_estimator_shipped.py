"""The shipped frozen estimators: small, genuine, and right about a twin trial they never saw."""

from __future__ import annotations

import math

import pytest

from estimators.estimator import FROZEN_DIR, FrozenEstimator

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
    # The paper's recipe plus the steady triangles of the campaigns (docs/estimator.md).
    assert generators.count("drivers.sim.dataset.make_training_dataset") == 3
    assert generators.count("orchestrator.estimator_reproduce.make_steady_dataset") == 3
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
