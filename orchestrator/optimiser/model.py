"""The surrogate: a BoTorch SingleTaskGP (ARD Matern 5/2, standardised outcome, float64).

Inputs arrive already scaled to the unit box by the search space, so no input transform is
needed and BoTorch has nothing to warn about. Hyperparameters travel as JSON: the *raw*
(unconstrained) parameter values, which load back bit for bit, so a fit warm-started from a
stored dictionary is the same computation in any process.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from botorch.exceptions.errors import ModelFittingError
from botorch.fit import fit_gpytorch_mll
from botorch.models import SingleTaskGP
from botorch.models.transforms.outcome import Standardize
from botorch.models.utils.gpytorch_modules import (
    get_gaussian_likelihood_with_gamma_prior,
    get_matern_kernel_with_gamma_prior,
)
from gpytorch.kernels import Kernel, ScaleKernel
from gpytorch.mlls import ExactMarginalLogLikelihood
from numpy.typing import NDArray

DTYPE = torch.float64

# Above this many observations the hyperparameters are fitted on an evenly spaced subset of
# this size and the full model is then conditioned on every observation with them fixed: the
# marginal likelihood's optimum barely moves past a few hundred points in 2-D, and each of its
# iterations costs a Cholesky of the whole kernel matrix.
FIT_SUBSET = 256
# L-BFGS-B iterations: a cold fit runs to convergence; a warm start begins next to the answer.
COLD_MAXITER = 200
WARM_MAXITER = 40


def build_gp(x_unit: NDArray[np.float64], y: NDArray[np.float64]) -> SingleTaskGP:
    """An unfitted GP on ``(n, 2)`` unit-box inputs and ``(n,)`` outcomes."""
    train_x = torch.as_tensor(x_unit, dtype=DTYPE)
    train_y = torch.as_tensor(y, dtype=DTYPE).reshape(-1, 1)
    return SingleTaskGP(
        train_x,
        train_y,
        covar_module=get_matern_kernel_with_gamma_prior(ard_num_dims=train_x.shape[-1]),
        likelihood=get_gaussian_likelihood_with_gamma_prior(),
        outcome_transform=Standardize(m=1),
    )


def hyperparameters(model: SingleTaskGP) -> dict[str, Any]:
    """JSON-able hyperparameters: ``raw`` (exact, for warm starts) and readable values.

    The single-rig GP (a ``ScaleKernel`` around Matern 5/2) reports ``lengthscale_unit`` and
    ``outputscale``; any other kernel (the rig model's sums and products) reports ``kernel``:
    each sub-kernel's path in the kernel tree with its lengthscales or outputscale.
    """
    raw = {name: p.detach().reshape(-1).tolist() for name, p in model.named_parameters()}
    kernel = model.covar_module
    noise = float(model.likelihood.noise.detach().reshape(-1)[0])
    if isinstance(kernel, ScaleKernel):
        return {
            "raw": raw,
            "lengthscale_unit": kernel.base_kernel.lengthscale.detach().reshape(-1).tolist(),
            "outputscale": float(kernel.outputscale.detach()),
            "noise": noise,
        }
    return {"raw": raw, "kernel": readable_kernel(kernel), "noise": noise}


def readable_kernel(kernel: Kernel) -> dict[str, dict[str, Any]]:
    """Every sub-kernel with a lengthscale or an outputscale, keyed by its path in the tree."""
    out: dict[str, dict[str, Any]] = {}
    for path, module in kernel.named_modules():
        entry: dict[str, Any] = {}
        if isinstance(module, ScaleKernel):
            entry["outputscale"] = float(module.outputscale.detach())
        elif isinstance(module, Kernel) and module.has_lengthscale:
            entry["lengthscale"] = module.lengthscale.detach().reshape(-1).tolist()
        if entry:
            out[path or "kernel"] = {"type": type(module).__name__, **entry}
    return out


def load_hyperparameters(model: SingleTaskGP, hp: dict[str, Any] | None) -> bool:
    """Set raw parameters from ``hp`` where names and shapes match; True if all were set."""
    if not hp or not isinstance(hp.get("raw"), dict):
        return False
    raw = hp["raw"]
    params = dict(model.named_parameters())
    if set(raw) != set(params):
        return False
    with torch.no_grad():
        for name, p in params.items():
            value = torch.as_tensor(raw[name], dtype=DTYPE)
            if value.numel() != p.numel() or not torch.all(torch.isfinite(value)):
                return False
        for name, p in params.items():
            p.copy_(torch.as_tensor(raw[name], dtype=DTYPE).reshape(p.shape))
    return True


def fit(
    x_unit: NDArray[np.float64],
    y: NDArray[np.float64],
    warm_start: dict[str, Any] | None = None,
    fit_subset: int = FIT_SUBSET,
    build: Callable[[NDArray[np.float64], NDArray[np.float64]], SingleTaskGP] = build_gp,
) -> tuple[SingleTaskGP, float]:
    """Fit the GP's hyperparameters (warm-started when given) and condition on all data.

    ``build`` makes the unfitted GP (:func:`build_gp`; the rig model's builder when the rig
    is an input). Returns the model in eval mode and the seconds spent fitting.
    """
    t0 = time.perf_counter()
    n = len(y)
    if n > fit_subset:
        idx = np.unique(np.linspace(0, n - 1, fit_subset).round().astype(np.int64))
        sub = build(x_unit[idx], y[idx])
    else:
        sub = build(x_unit, y)
    warm = load_hyperparameters(sub, warm_start)
    mll = ExactMarginalLogLikelihood(sub.likelihood, sub)
    maxiter = WARM_MAXITER if warm else COLD_MAXITER
    # If every attempt fails (BoTorch already retries from prior samples), go on with the
    # hyperparameters the last attempt left rather than stop the campaign: still a valid GP.
    with contextlib.suppress(ModelFittingError):
        fit_gpytorch_mll(mll, optimizer_kwargs={"options": {"maxiter": maxiter}})
    if n > fit_subset:
        model = build(x_unit, y)
        load_hyperparameters(model, hyperparameters(sub))
    else:
        model = sub
    model.eval()
    return model, time.perf_counter() - t0


def outcome_standardize(model: SingleTaskGP) -> Standardize:
    """The GP's outcome transform (:func:`build_gp` always gives it a ``Standardize``)."""
    tf = model.outcome_transform
    if not isinstance(tf, Standardize):
        raise TypeError(f"the GP's outcome transform must be Standardize, got {type(tf).__name__}")
    return tf


def noise_std(model: SingleTaskGP) -> float:
    """The fitted observation-noise standard deviation in outcome units."""
    stdv = float(outcome_standardize(model).stdvs.reshape(-1)[0])
    return float(model.likelihood.noise.detach().reshape(-1)[0]) ** 0.5 * stdv
