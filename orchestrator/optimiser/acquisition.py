"""The acquisition to maximise, built by name, and the map that keeps its search in the limits.

Each acquisition is a class in its own module under ``orchestrator/optimiser/acquisitions/``,
registered there by name; :func:`make` builds one. :class:`BoxMap` and :class:`OnBox` let
L-BFGS-B search a unit box that maps onto the feasible settings only.
"""

from __future__ import annotations

import math

import torch
from botorch.acquisition import AcquisitionFunction
from torch import Tensor

from orchestrator.optimiser.acquisitions import load
from orchestrator.optimiser.predictive import CachedPosterior
from orchestrator.optimiser.space import Choice, SearchSpace


def make(
    name: str,
    model: CachedPosterior,
    duration_model: CachedPosterior | None = None,
    ucb_beta: float = 2.0,
) -> AcquisitionFunction:
    """The acquisition to *maximise* for ``name`` on the (unit-box) model."""
    return load(name)(ucb_beta).build(model, duration_model)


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
