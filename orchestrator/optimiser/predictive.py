"""The exact GP predictive with the training-set solves done once, for the acquisition search.

A proposal evaluates the posterior of one fitted model a few hundred times (raw candidates,
the L-BFGS-B steps with their gradients, up to six searches when expected-improvement-plus
retries). Each ``SingleTaskGP.posterior`` call goes through gpytorch's lazy kernel tensors,
distributions and BoTorch's outcome untransform: about 7 ms of Python per call on the
development machine, whatever the size of the data, which made the search cost ten times its
arithmetic (0.9 s a proposal at 200 trials in a converged campaign). :class:`CachedPosterior`
keeps the same numbers (the model's own kernel, mean and noise; the Cholesky factor of the
noisy training covariance and the weights computed once) and evaluates

    mean(x) = m + k(x, X) alpha,        var(x) = k(x, x) - |L^-1 k(X, x)|^2

in a handful of tensor operations, in outcome units (BoTorch's ``Standardize`` undone). The
variances are exact at any ``n`` (gpytorch's fast path, LOVE, is an approximation above its
rank). ``signal_variance_factor`` scales the kernel's signal variance for the
expected-improvement-plus retries without building another GP.

The rig model (orchestrator/optimiser/rigs_model.py) has a third, categorical input: the
rig's code. With ``rig_code`` the posterior is that model seen at one rig: it takes the same
``(..., 2)`` unit-box settings as the single-rig GP and appends the code as a fixed third
column, so the acquisitions, the EI incumbent and the search need no rig-specific code.
"""

from __future__ import annotations

from typing import Any

import torch
from botorch.models import SingleTaskGP
from botorch.models.model import Model
from botorch.posteriors.torch import TorchPosterior
from gpytorch.kernels import MaternKernel, RBFKernel, ScaleKernel
from linear_operator import LinearOperator
from linear_operator.utils.cholesky import psd_safe_cholesky
from torch import Tensor
from torch.distributions import Normal

from orchestrator.optimiser.model import outcome_standardize

# Floor on the predictive variance (standardised units): rounding can make the subtraction a
# hair negative at a training input, and a zero would give an infinite gradient of the std.
MIN_VARIANCE = 1e-12


def _dense(k: Tensor | LinearOperator) -> Tensor:
    # A sum or product of kernels answers with a lazy operator; the search needs the matrix.
    return k.to_dense() if isinstance(k, LinearOperator) else k


class CachedPosterior(Model):
    """Exact latent posterior of a fitted, single-output ``SingleTaskGP`` (eval mode).

    With the single-rig GP's kernel, a ``ScaleKernel`` around a stationary kernel (BoTorch's
    Matern 5/2 here), the prior variance at any point is the outputscale; any other kernel
    (the rig model's) gives it as the kernel's diagonal at the point.

    ``posterior(X)`` takes ``(..., q, d)`` unit-box inputs and returns independent normals of
    shape ``(..., q, 1)`` (the marginals: what BoTorch's analytic acquisitions use). With
    ``rig_code`` the GP's last input is the rig: ``X`` is ``(..., q, d - 1)``, evaluated at
    that rig, and ``train_inputs`` holds the training settings without their rig column.
    """

    def __init__(
        self,
        gp: SingleTaskGP,
        signal_variance_factor: float = 1.0,
        rig_code: float | None = None,
    ) -> None:
        super().__init__()
        if not signal_variance_factor > 0:
            raise ValueError(f"signal_variance_factor must be > 0, got {signal_variance_factor!r}")
        self.factor = float(signal_variance_factor)
        self.kernel = gp.covar_module
        self.rig_code = None if rig_code is None else float(rig_code)
        # The GP's own attributes, for code that looks at the data (the EI incumbent).
        self.train_inputs = gp.train_inputs
        if self.rig_code is not None:
            self.train_inputs = (gp.train_inputs[0][..., :-1],)
        self.train_targets = gp.train_targets
        x = gp.train_inputs[0]
        with torch.no_grad():
            k_xx = self.factor * _dense(self.kernel.forward(x, x))
            noise = gp.likelihood.noise.reshape(-1)[0]
            chol = psd_safe_cholesky(k_xx + noise * torch.eye(len(x), dtype=x.dtype))
            self.constant = gp.mean_module.constant.detach().reshape(())
            resid = (gp.train_targets - self.constant).unsqueeze(-1)
            self.alpha = torch.cholesky_solve(resid, chol)  # (n, 1)
            self.chol = chol
            # The single-rig kernel's prior variance, the same everywhere (None: per point).
            self.outputscale: Tensor | None = None
            if isinstance(self.kernel, ScaleKernel) and isinstance(
                self.kernel.base_kernel, (MaternKernel, RBFKernel)
            ):
                self.outputscale = self.kernel.outputscale.detach().reshape(())
            tf = outcome_standardize(gp)
            self.y_mean = tf.means.detach().reshape(())
            self.y_std = tf.stdvs.detach().reshape(())
        self.train_x = x

    def mean_and_variance(self, X: Tensor) -> tuple[Tensor, Tensor]:
        """Posterior mean and variance of the latent objective, ``(..., q)``, outcome units."""
        if self.rig_code is not None:
            X = torch.cat([X, torch.full_like(X[..., :1], self.rig_code)], dim=-1)
        k = self.factor * _dense(self.kernel.forward(X, self.train_x))  # (..., q, n)
        mean = self.constant + (k @ self.alpha).squeeze(-1)
        # One triangular solve for all points (a batched solve would copy L per point).
        flat = k.reshape(-1, k.shape[-1])
        v = torch.linalg.solve_triangular(self.chol, flat.transpose(0, 1), upper=False)
        # A stationary kernel's prior variance is its signal variance everywhere.
        if self.outputscale is not None:
            prior = self.factor * self.outputscale
        else:
            prior = self.factor * _dense(self.kernel.forward(X, X, diag=True))
        var = (prior - v.pow(2).sum(0).reshape(k.shape[:-1])).clamp_min(MIN_VARIANCE)
        return self.y_mean + self.y_std * mean, var * self.y_std**2

    def posterior(self, X: Tensor, *args: Any, **kwargs: Any) -> TorchPosterior:
        if args or any(v is not None for v in kwargs.values()):
            # Output indices, observation noise and posterior transforms are not used by the
            # search; refuse them rather than silently ignore them.
            raise ValueError("CachedPosterior.posterior takes only X")
        mean, var = self.mean_and_variance(X)
        return TorchPosterior(Normal(mean.unsqueeze(-1), var.sqrt().unsqueeze(-1), False))

    @property
    def num_outputs(self) -> int:
        return 1

    @property
    def batch_shape(self) -> torch.Size:
        return torch.Size()
