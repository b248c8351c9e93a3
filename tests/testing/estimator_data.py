"""A synthetic, exactly known pressure-to-shape mapping for the estimator's tests.

The shape q(t) is a sum of swept sinusoids; the pressures are a fixed nonlinear function of
it passed through a first-order lag (like tubing), plus a little noise. An estimator that
learns anything real must invert it; nothing here comes from the estimator's own code.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy.signal import lfilter

from estimators.dataset import ShapeDataset

if TYPE_CHECKING:
    from estimators.training import TrainingConfig

LENGTH_M = 0.22


def true_shape(t: np.ndarray, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    # Frequency wanders smoothly between 0.5 and 2.5 Hz; amplitude between 0.4 and 1.2 rad.
    knots = np.linspace(t[0], t[-1], max(4, int((t[-1] - t[0]) / 2)))
    f = np.interp(t, knots, rng.uniform(0.5, 2.5, knots.size))
    a = np.interp(t, knots, rng.uniform(0.4, 1.2, knots.size))
    phase = 2 * np.pi * np.cumsum(f) * (t[1] - t[0])
    q1 = a * np.sin(phase)
    q2 = -0.7 * a * np.sin(phase - 0.6)
    return np.stack([q1, q2], axis=1)


def pressures_from_shape(q: np.ndarray, fs: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed + 1000)
    q1, q2 = q[:, 0], q[:, 1]
    raw = np.stack([1.5 * q1 + 0.4 * q2, -1.0 * q1 + 0.3 * q1**2, 0.8 * q2 - 0.5 * q1 * q2], axis=1)
    tau = 0.02  # s, the tubing lag
    alpha = 1 - np.exp(-1 / (fs * tau))
    lagged = lfilter(
        [alpha], [1, alpha - 1], raw, axis=0, zi=np.zeros((1, 3)) + raw[:1] * (1 - alpha)
    )[0]
    return 101.3 + lagged + rng.normal(0, 0.005, raw.shape)


def make_dataset(
    duration_s: float, seed: int, fs: float = 1000.0, fps: float = 60.0
) -> ShapeDataset:
    t = np.arange(int(duration_s * fs)) / fs
    q = true_shape(t, seed)
    p = pressures_from_shape(q, fs, seed)
    t_label = np.arange(int(duration_s * fps)) / fps
    q_label = np.stack([np.interp(t_label, t, q[:, j]) for j in range(2)], axis=1)
    c = np.stack(
        [
            np.zeros_like(t_label),
            -q_label[:, 0] / (2 * LENGTH_M),
            -q_label[:, 1] / (6 * LENGTH_M**2),
        ],
        axis=1,
    )
    return ShapeDataset(
        sensor_t_s=t,
        pressure_kpa=p,
        base_angle_rad=np.zeros_like(t),
        label_t_s=t_label,
        label_q=q_label,
        label_poly_c=c,
        label_valid=np.ones(t_label.size, dtype=bool),
        length_m=LENGTH_M,
        material="other",
        sample_rate_hz=fs,
        camera_fps=fps,
        provenance={"generator": "tests.testing.estimator_data", "seed": seed},
    )


def small_training(
    epochs: int,
    width: int,
    *,
    batch_size: int = 8,
    window_steps: int = 100,
    hop_steps: tuple[int, int] = (50, 50),
) -> TrainingConfig:
    """A training run small enough for a test: ``width`` units in the LSTM and in the
    fully connected layer, ``hop_steps`` the (training, inference) hops."""
    from estimators.training import TrainingConfig

    return TrainingConfig(
        epochs=epochs,
        hidden_size=width,
        fc_size=width,
        batch_size=batch_size,
        window_steps=window_steps,
        train_hop_steps=hop_steps[0],
        inference_hop_steps=hop_steps[1],
    )
