"""The cached predictive used by the acquisition search is the GP's exact posterior.

Truths: the textbook GP predictive equations written out in numpy/scipy from the fitted
hyperparameters (Matern 5/2 in closed form), gpytorch's own exact posterior, and finite
differences for the gradients L-BFGS-B follows.
"""

from __future__ import annotations

from collections.abc import Iterator

import gpytorch
import numpy as np
import pytest
import scipy.linalg
import torch

from orchestrator.optimiser import model as gp
from orchestrator.optimiser.predictive import CachedPosterior

Fitted = tuple[gp.SingleTaskGP, np.ndarray, np.ndarray]


@pytest.fixture(scope="module")
def fitted() -> Iterator[Fitted]:
    """One GP fitted to 60 noisy points (single-threaded: the machine's cores are shared)."""
    rng = np.random.default_rng(0)
    x = rng.random((60, 2))
    y = np.sin(6 * x[:, 0]) + 2 * x[:, 1] + rng.normal(0, 0.05, 60)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with gpytorch.settings.max_cholesky_size(10**6):
            model, _ = gp.fit(x, y)
        yield model, x, y
    finally:
        torch.set_num_threads(threads)


def _numpy_predictive(
    model: gp.SingleTaskGP, x: np.ndarray, y: np.ndarray, xs: np.ndarray, factor: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """mean and latent variance from the hyperparameters, outcome units (Rasmussen eq. 2.25-26)."""
    ls = model.covar_module.base_kernel.lengthscale.detach().numpy().reshape(-1)
    s2 = factor * float(model.covar_module.outputscale.detach())
    noise = float(model.likelihood.noise.detach().reshape(-1)[0])
    c = float(model.mean_module.constant.detach())
    mu, sd = y.mean(), y.std(ddof=1)  # BoTorch's Standardize

    def matern52(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        r = np.sqrt((((a[:, None, :] - b[None, :, :]) / ls) ** 2).sum(-1))
        return s2 * (1 + np.sqrt(5) * r + 5 * r**2 / 3) * np.exp(-np.sqrt(5) * r)

    ys = (y - mu) / sd
    k = matern52(x, x) + noise * np.eye(len(x))
    cho = scipy.linalg.cho_factor(k, lower=True)
    ks = matern52(xs, x)
    mean = c + ks @ scipy.linalg.cho_solve(cho, ys - c)
    var = s2 - np.einsum("ij,ji->i", ks, scipy.linalg.cho_solve(cho, ks.T))
    return mu + sd * mean, var * sd**2


@pytest.mark.parametrize("factor", [1.0, 37.0, 3.7e4])
def test_matches_the_textbook_predictive(fitted: Fitted, factor: float) -> None:
    model, x, y = fitted
    xs = np.random.default_rng(1).random((25, 2))
    mean, var = CachedPosterior(model, signal_variance_factor=factor).mean_and_variance(
        torch.as_tensor(xs).unsqueeze(-2)
    )
    ref_mean, ref_var = _numpy_predictive(model, x, y, xs, factor)
    np.testing.assert_allclose(mean.detach().numpy().reshape(-1), ref_mean, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(var.detach().numpy().reshape(-1), ref_var, rtol=1e-6, atol=1e-12)


def test_matches_gpytorch_exact_posterior_in_batches(fitted: Fitted) -> None:
    model, _, _ = fitted
    xs = torch.as_tensor(np.random.default_rng(3).random((7, 5, 2)))  # (batch, q, d)
    with (
        torch.no_grad(),
        gpytorch.settings.max_cholesky_size(10**6),
        gpytorch.settings.fast_pred_var(False),
    ):
        post = model.posterior(xs)
        mean, var = CachedPosterior(model).mean_and_variance(xs)
    np.testing.assert_allclose(mean.numpy(), post.mean.squeeze(-1).numpy(), rtol=1e-9)
    np.testing.assert_allclose(var.numpy(), post.variance.squeeze(-1).numpy(), rtol=1e-7)


def test_gradients_agree_with_finite_differences(fitted: Fitted) -> None:
    model, _, _ = fitted
    cached = CachedPosterior(model)
    x = torch.tensor([[[0.31, 0.62]], [[0.77, 0.15]]], dtype=torch.float64, requires_grad=True)

    def both(z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return cached.mean_and_variance(z)

    assert torch.autograd.gradcheck(both, (x,), eps=1e-6, atol=1e-6)


def test_variance_vanishes_towards_noise_level_at_a_training_input(fitted: Fitted) -> None:
    # At a training input the latent variance is below the noise variance (a known fact of
    # GP regression: var <= s2 * noise / (s2 + noise) for one observation, less with more).
    model, x, _ = fitted
    cached = CachedPosterior(model)
    with torch.no_grad():
        _, var = cached.mean_and_variance(torch.as_tensor(x[:1]))
    noise_var = float(model.likelihood.noise.detach().reshape(-1)[0]) * float(
        model.outcome_transform.stdvs.reshape(-1)[0] ** 2
    )
    assert 0 < float(var) < noise_var


def test_refuses_a_bad_factor_and_extra_posterior_arguments(fitted: Fitted) -> None:
    model, _, _ = fitted
    with pytest.raises(ValueError, match="signal_variance_factor"):
        CachedPosterior(model, signal_variance_factor=0.0)
    with pytest.raises(ValueError, match="only X"):
        CachedPosterior(model).posterior(torch.zeros(1, 1, 2, dtype=torch.float64), [0])
