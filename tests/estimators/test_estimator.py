"""Training learns a known mapping, reproducibly; Table I metrics match closed forms."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad

from estimators.evaluation import table_from_frames, table_one
from estimators.lstm import window_starts
from estimators.training import TrainingConfig, train_estimator
from tests.testing.estimator_data import LENGTH_M, make_dataset, small_training

SMALL = small_training(8, 12, batch_size=4, window_steps=150, hop_steps=(15, 75))


@pytest.fixture(scope="module")
def synthetic_run():  # type: ignore[no-untyped-def]
    train = make_dataset(40.0, seed=1)
    return train_estimator([train], SMALL, progress=False)


@pytest.mark.slow
def test_training_learns_the_synthetic_mapping(synthetic_run) -> None:  # type: ignore[no-untyped-def]
    losses = synthetic_run.epoch_losses
    # Normalised targets: predicting their mean scores 1.0. The mapping is exactly learnable
    # up to the sensor noise, so a working recipe must get far below that.
    assert losses[0] > losses[-1]
    assert losses[-1] < 0.03
    held_out = make_dataset(15.0, seed=2)  # another seed: other frequencies and amplitudes
    row = table_one(synthetic_run.estimator, [held_out])
    assert row.nrmse_seg1 < 0.05 and row.nrmse_seg2 < 0.05
    assert not row.out_of_distribution


@pytest.mark.slow
def test_training_is_reproducible_bit_for_bit(synthetic_run) -> None:  # type: ignore[no-untyped-def]
    again = train_estimator([make_dataset(40.0, seed=1)], SMALL, progress=False)
    assert again.estimator.content_hash == synthetic_run.estimator.content_hash
    other = train_estimator(
        [make_dataset(40.0, seed=1)],
        TrainingConfig(**{**SMALL.__dict__, "seed": 1, "epochs": 1}),
        progress=False,
    )
    assert other.estimator.content_hash != synthetic_run.estimator.content_hash


@pytest.mark.slow
def test_adam_recipe_converges_further_than_the_papers_in_as_many_epochs(  # type: ignore[no-untyped-def]
    synthetic_run,
) -> None:
    # What the shipped checkpoints rely on (docs/estimator.md): with the same network, data
    # and epochs, Adam with a cosine decay ends at a lower loss than the paper's SGD.
    adam = train_estimator(
        [make_dataset(40.0, seed=1)],
        TrainingConfig(
            **{**SMALL.__dict__, "optimizer": "adam", "learning_rate": 3e-3, "grad_clip": 1.0}
        ),
        progress=False,
    )
    assert adam.epoch_losses[-1] < 0.7 * synthetic_run.epoch_losses[-1]
    recipe = adam.estimator.metadata["training"]["recipe"]
    assert (recipe["optimizer"], recipe["grad_clip"]) == ("adam", 1.0)
    held_out = make_dataset(15.0, seed=2)
    assert (
        table_one(adam.estimator, [held_out]).nrmse_seg1
        < table_one(synthetic_run.estimator, [held_out]).nrmse_seg1
    )


def test_paper_recipe_is_the_default() -> None:
    cfg = TrainingConfig()
    assert (cfg.learning_rate, cfg.momentum, cfg.lr_decay) == (0.01, 0.8, 0.85)
    assert cfg.epochs_for("dragonskin") == 35 and cfg.epochs_for("ecoflex") == 20
    assert (cfg.optimizer, cfg.grad_clip) == ("sgd", None)


@pytest.mark.parametrize(
    "field,value",
    [
        ("model", "spline"),
        ("epochs", 0),
        ("batch_size", 0),
        ("momentum", 1.0),
        ("input_centering", "mean"),
        ("learning_rate", -1.0),
        ("optimizer", "rmsprop"),
        ("grad_clip", 0.0),
    ],
)
def test_bad_training_options_name_the_field(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        TrainingConfig(**{field: value})


def test_training_refuses_mixed_channels() -> None:
    a = make_dataset(5.0, seed=1)
    b = make_dataset(5.0, seed=2)
    b = type(b)(**{**b.__dict__, "channels": ("p1", "p2", "p9")})
    with pytest.raises(ValueError, match="channels"):
        train_estimator([a, b], SMALL, progress=False)


def test_windows_cover_the_sequence() -> None:
    starts = window_starts(1000, 200, 90)
    assert starts[0] == 0 and starts[-1] == 800
    assert np.all(np.diff(starts) <= 90)


def test_nrmse_of_a_known_offset() -> None:
    t = np.linspace(0, 4, 400)
    truth = np.stack([0.8 * np.sin(2 * np.pi * t), -0.5 * np.cos(2 * np.pi * t)], axis=1)
    est = truth + np.array([0.016, -0.02])
    row = table_from_frames("affine", est, truth, LENGTH_M)
    # RMSE of a constant offset is the offset; the range of the truth is 2 * amplitude.
    assert row.nrmse_seg1 == pytest.approx(0.016 / np.ptp(truth[:, 0]), rel=1e-12)
    assert row.nrmse_seg2 == pytest.approx(0.02 / np.ptp(truth[:, 1]), rel=1e-12)


def test_tip_error_against_quadrature_of_equation_3() -> None:
    # Truth: random affine shapes; estimate: straight (tip at (0, L)). The true tips come
    # from adaptive quadrature of the paper's equation (3), not from estimators.shape.
    rng = np.random.default_rng(0)
    truth = np.stack([rng.uniform(-1.5, 1.5, 60), rng.uniform(-2.0, 2.0, 60)], axis=1)
    est = np.zeros_like(truth)
    row = table_from_frames("affine", est, truth, LENGTH_M)

    def tip(q1: float, q2: float) -> tuple[float, float]:
        alpha = lambda s: q1 * s + q2 * s**2 / 2  # noqa: E731
        x = -LENGTH_M * quad(lambda s: np.sin(alpha(s)), 0, 1, epsabs=1e-13)[0]
        y = LENGTH_M * quad(lambda s: np.cos(alpha(s)), 0, 1, epsabs=1e-13)[0]
        return x, y

    tips = np.array([tip(*q) for q in truth])
    dist = np.hypot(tips[:, 0], tips[:, 1] - LENGTH_M)
    assert row.abs_tip_error_mean_mm == pytest.approx(1e3 * dist.mean(), rel=1e-9)
    assert row.abs_tip_error_std_mm == pytest.approx(1e3 * dist.std(), rel=1e-9)
    assert row.tip_range_mm == pytest.approx(1e3 * np.ptp(tips[:, 0]), rel=1e-9)
    assert row.rel_tip_error == pytest.approx(dist.mean() / np.ptp(tips[:, 0]), rel=1e-9)


def test_polynomial_segments_are_c2_and_c3() -> None:
    t = np.linspace(0, 2, 200)
    truth = np.stack([0.01 * np.sin(t), 2.0 * np.sin(3 * t), -5.0 * np.cos(3 * t)], axis=1)
    est = truth + np.array([0.5, 0.1, 0.0])  # c1 error must not enter the segment NRMSEs
    row = table_from_frames("polynomial", est, truth, LENGTH_M)
    assert row.nrmse_seg1 == pytest.approx(0.1 / np.ptp(truth[:, 1]), rel=1e-12)
    assert row.nrmse_seg2 == 0.0


def test_table_refuses_still_labels() -> None:
    truth = np.zeros((10, 2))
    with pytest.raises(ValueError, match="do not move"):
        table_from_frames("affine", truth, truth, LENGTH_M)


@pytest.mark.parametrize("n", [57, 200, 1000, 1234])
def test_stitched_windows_put_every_output_at_its_own_step(n: int) -> None:
    # With the recurrent weights zeroed and the forget gates shut, the network is memoryless:
    # step t's output depends on x[t] alone, so any slip in cutting and stitching windows
    # would show.
    import torch

    from estimators.lstm import Architecture, ShapeLSTM, predict_sequence

    torch.manual_seed(3)
    model = ShapeLSTM(Architecture(3, 8, 8, 2)).eval()
    with torch.no_grad():
        for name, param in model.lstm.named_parameters():
            if name.startswith("weight_hh"):
                param.zero_()
            if name.startswith("bias_ih"):
                param[8:16] = -1e4  # PyTorch gate order i, f, g, o: f is rows H..2H
    x = np.random.default_rng(n).standard_normal((n, 3)).astype(np.float32)
    out = predict_sequence(model, x, window=200, hop=70, threads=1)
    with torch.no_grad():
        pointwise = model(torch.from_numpy(x)[:, None, :])[:, 0].numpy()
    np.testing.assert_allclose(out, pointwise, rtol=1e-5, atol=1e-6)
