"""Acquisition functions by name, and the map that keeps their optimiser inside the rig's limits.

All EI variants use bayesopt's noisy incumbent: the best *posterior mean* at the observed
settings, not the best raw observation, so one lucky noisy reading does not stall the search.
EI is maximised in log space (BoTorch's LogExpectedImprovement: same maximiser as EI, without
its vanishing gradients); the stored value is EI itself for the ``*_plus`` variants.
"""

from __future__ import annotations

import math

import torch
from botorch.acquisition import AcquisitionFunction, LogExpectedImprovement, UpperConfidenceBound
from torch import Tensor

from orchestrator.optimiser.predictive import CachedPosterior
from orchestrator.optimiser.space import Choice, SearchSpace

ACQUISITIONS = ("ei_plus", "ei_per_second_plus", "log_ei", "ucb", "random", "grid")
MODEL_ACQUISITIONS = ("ei_plus", "ei_per_second_plus", "log_ei", "ucb")


# The incumbent is sought among this many best-observed settings: the best posterior mean
# sits at (or next to) a high observation, and predicting at all n inputs costs an n x n solve.
INCUMBENT_CANDIDATES = 64


def incumbent(model: CachedPosterior) -> Tensor:
    """Best posterior mean at the observed settings (outcome units)."""
    import gpytorch

    x = model.train_inputs[0]
    y = model.train_targets  # standardised, same order as x
    if x.shape[-2] > INCUMBENT_CANDIDATES:
        x = x[torch.topk(y, INCUMBENT_CANDIDATES).indices]
    # Only the mean is needed: skipping the variances avoids another solve.
    with torch.no_grad(), gpytorch.settings.skip_posterior_variances(True):
        return model.posterior(x).mean.max()


class LogEIPerSecond(AcquisitionFunction):
    """log(EI(x) / T(x)) with ``T = exp(mean of a GP on log duration)`` (bayesopt's EI/s)."""

    def __init__(
        self, model: CachedPosterior, best_f: Tensor, duration_model: CachedPosterior
    ) -> None:
        super().__init__(model)
        self.log_ei = LogExpectedImprovement(model, best_f=best_f)
        self.duration_model = duration_model

    def forward(self, X: Tensor) -> Tensor:
        log_t = self.duration_model.posterior(X).mean.squeeze(-1).squeeze(-1)
        return self.log_ei(X) - log_t


def make(
    name: str,
    model: CachedPosterior,
    duration_model: CachedPosterior | None = None,
    ucb_beta: float = 2.0,
) -> AcquisitionFunction:
    """The acquisition to *maximise* for ``name`` on the (unit-box) model."""
    if name in ("ei_plus", "log_ei"):
        return LogExpectedImprovement(model, best_f=incumbent(model))
    if name == "ei_per_second_plus":
        if duration_model is None:
            return LogExpectedImprovement(model, best_f=incumbent(model))
        return LogEIPerSecond(model, incumbent(model), duration_model)
    if name == "ucb":
        return UpperConfidenceBound(model, beta=ucb_beta)
    raise ValueError(f"acquisition must be one of {MODEL_ACQUISITIONS}, got {name!r}")


def reported_value(name: str, raw: float) -> float:
    """What the store keeps: EI (or EI per second) for the plus variants, else the raw value."""
    if name in ("ei_plus", "ei_per_second_plus"):
        return math.exp(raw) if raw > -700 else 0.0
    return raw


class BoxMap:
    """Torch twin of :func:`orchestrator.optimiser.space.from_box` for one fixed set value.

    ``z`` lives in the unit square; the continuous axes are stretched so that every ``z``
    respects the space bounds and the speed limit, which lets L-BFGS-B optimise over a box.
    A set-valued axis is held at ``fixed_*`` (a tensor broadcastable to ``z[..., 0]``, one
    value per restart); its coordinate of ``z`` is ignored.
    """

    def __init__(
        self, space: SearchSpace, fixed_f: Tensor | None = None, fixed_a: Tensor | None = None
    ) -> None:
        (self.f_lo, self.a_lo), (self.f_hi, self.a_hi) = space.bounds.tolist()
        self.v = space.max_speed_deg_s
        self.fixed_f = fixed_f
        self.fixed_a = fixed_a
        lo, hi = space.bounds
        self.lo = torch.as_tensor(lo, dtype=torch.float64)
        span = hi - lo
        self.span = torch.as_tensor(span, dtype=torch.float64)
        self.pinned = torch.as_tensor(span <= 0)
        self.continuous = (
            not isinstance(space.frequency_hz, Choice),
            not isinstance(space.amplitude_deg, Choice),
        )

    def _f_max(self, a: Tensor) -> Tensor:
        if self.v is None:
            return torch.full_like(a, self.f_hi)
        limit = torch.where(a > 0, self.v / (4.0 * a.clamp_min(1e-300)), math.inf)
        return limit.clamp(max=self.f_hi)

    def _a_max(self, f: Tensor) -> Tensor:
        if self.v is None:
            return torch.full_like(f, self.a_hi)
        return (self.v / (4.0 * f)).clamp(max=self.a_hi)

    def to_setting(self, z: Tensor) -> Tensor:
        zf, za = z[..., 0].clamp(0, 1), z[..., 1].clamp(0, 1)
        if self.fixed_f is not None:
            f = self.fixed_f.expand_as(zf)
            a = (
                self.fixed_a.expand_as(za)
                if self.fixed_a is not None
                else self.a_lo + za * (self._a_max(f).clamp(min=self.a_lo) - self.a_lo)
            )
        else:
            if self.fixed_a is not None:
                a = self.fixed_a.expand_as(za)
            else:
                a_top = self._a_max(torch.tensor(self.f_lo, dtype=z.dtype)).clamp(min=self.a_lo)
                a = self.a_lo + za * (a_top - self.a_lo)
            f = self.f_lo + zf * (self._f_max(a).clamp(min=self.f_lo) - self.f_lo)
        return torch.stack([f, a], dim=-1)

    def to_unit(self, x: Tensor) -> Tensor:
        safe = torch.where(self.pinned, torch.ones_like(self.span), self.span)
        return torch.where(self.pinned, torch.full_like(x, 0.5), (x - self.lo) / safe)

    def to_z(self, x: Tensor) -> Tensor:
        """Inverse map for a starting point (continuous axes only)."""
        f, a = x[..., 0], x[..., 1]
        if self.fixed_f is not None:
            top = self._a_max(f).clamp(min=self.a_lo) - self.a_lo
            za = torch.where(top > 0, (a - self.a_lo) / top.clamp_min(1e-300), 0.5)
            return torch.stack([torch.full_like(f, 0.5), za.clamp(0, 1)], dim=-1)
        if self.fixed_a is not None:
            za = torch.full_like(a, 0.5)
        else:
            a_top = self._a_max(torch.tensor(self.f_lo, dtype=x.dtype)).clamp(min=self.a_lo)
            za = torch.where(
                a_top > self.a_lo, (a - self.a_lo) / (a_top - self.a_lo).clamp_min(1e-300), 0.5
            )
        top = self._f_max(a).clamp(min=self.f_lo) - self.f_lo
        zf = torch.where(top > 0, (f - self.f_lo) / top.clamp_min(1e-300), 0.5)
        return torch.stack([zf.clamp(0, 1), za.clamp(0, 1)], dim=-1)


class OnBox(AcquisitionFunction):
    """An acquisition evaluated through a :class:`BoxMap` (so its argument is ``z``)."""

    def __init__(self, acqf: AcquisitionFunction, box: BoxMap) -> None:
        super().__init__(acqf.model)
        self.acqf = acqf
        self.box = box

    def forward(self, X: Tensor) -> Tensor:
        return self.acqf(self.box.to_unit(self.box.to_setting(X)))
