"""The rig as an input of the GP, for a campaign whose rigs differ (``rigs.differ: true``).

Another tentacle, tank or estimator can change the landscape: the same (f, A) need not give
the same objective on two rigs. The model is then BoTorch's ``MixedSingleTaskGP`` on
``(f_unit, A_unit, rig)``, the rig a categorical input (its code, a float). Its kernel is

    k = s1 (k_cont1 + s_cat k_cat1) + s2 k_cont2 k_cat2

so it can learn a constant offset between rigs (the ``s_cat k_cat1`` term: a per-rig
constant, correlated across rigs by ``exp(-1 / lengthscale)``) and a different shape (the
product term), and it still pools what the rigs share. The continuous kernels are Matern 5/2
with the single-rig GP's Gamma(3, 6) lengthscale prior, and the likelihood is the single-rig
GP's, so the two models assume the same smoothness and noise; only the rig is new.

**Codes.** The rig names are mapped to codes 0, 1, 2, ... in a fixed order: a trial whose rig
was not recorded (``Observation.rig`` None, e.g. from before the workers had names) first,
as a rig of its own, then the distinct names of the completed observations, the pending
trials' rigs and the target rig, sorted. The categorical kernel looks only at whether two
codes are equal, so the numbers do not depend on the order; it is fixed so that the stored
proposal's ``hyperparameters["rigs"]`` (``names``: the name of each code) can be audited and
the proposal re-derived from its inputs.

The EI incumbent is the best posterior mean at the target rig over the observed settings
(whichever rig measured them); past 64 observations it is sought among the 64 best-observed,
over all rigs, as for one rig (``INCUMBENT_CANDIDATES``, acquisitions/_incumbent.py). Past
``fit_subset`` observations the hyperparameters are fitted on an evenly spaced subset, as for
one rig.

The initial design, grid and random phases ignore the rig (one design for all rigs); the
duration model of EI per second is shared by the rigs (a trial's duration follows its
setting and the protocol, not the tentacle).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from numpy.typing import NDArray

from orchestrator.trial_state import TrialStatus

if TYPE_CHECKING:
    from botorch.models import MixedSingleTaskGP
    from gpytorch.kernels import Kernel

    from orchestrator.optimiser.types import Observation

# The rig's column in the model's inputs (after f_unit and A_unit).
RIG_DIM = 2


@dataclass(frozen=True)
class RigCodes:
    """The rigs of one proposal: ``names[code]`` is the rig of that code; ``rig`` the target;
    ``pending`` the rig of each pending setting."""

    names: tuple[str | None, ...]
    rig: str
    pending: tuple[str | None, ...] = ()

    def code(self, name: str | None) -> float:
        return float(self.names.index(name))

    @property
    def rig_code(self) -> float:
        return self.code(self.rig)

    def inputs(
        self, x_unit: NDArray[np.float64], rigs: Sequence[str | None]
    ) -> NDArray[np.float64]:
        """``(n, 2)`` unit-box settings with each one's rig code as a third column."""
        x = np.asarray(x_unit, dtype=np.float64).reshape(-1, 2)
        if len(rigs) != len(x):
            raise ValueError(f"{len(x)} settings but {len(rigs)} rigs")
        codes = np.array([self.code(r) for r in rigs], dtype=np.float64).reshape(-1, 1)
        return np.hstack([x, codes])

    def to_json(self) -> dict[str, Any]:
        return {"names": list(self.names), "rig": self.rig, "rig_code": int(self.rig_code)}


def _rig_name(value: object, where: str, allow_none: bool) -> str | None:
    if value is None and allow_none:
        return None
    if not isinstance(value, str) or not value.strip():
        what = "a worker name (a non-empty str)" + (" or None" if allow_none else "")
        raise ValueError(f"{where} must be {what}, got {value!r}")
    return value


def rig_codes(
    history: Sequence[Observation],
    pending: Sequence[object],
    pending_rigs: Sequence[str | None] | None,
    rig: str | None,
) -> RigCodes:
    """Check the rig arguments of a proposal (clear ValueErrors) and number the rigs."""
    target = _rig_name(rig, "rig (the rig the proposal is for, with rigs.differ)", False)
    assert target is not None
    if pending_rigs is None:
        if pending:
            raise ValueError(
                f"pending_rigs must give the rig of each of the {len(pending)} pending "
                "settings when the model takes the rig as an input (rigs.differ)"
            )
        pending_rigs = ()
    if isinstance(pending_rigs, str) or len(pending_rigs) != len(pending):
        raise ValueError(
            f"pending_rigs must hold one rig per pending setting ({len(pending)}), "
            f"got {pending_rigs!r}"
        )
    running = tuple(_rig_name(r, f"pending_rigs[{i}]", True) for i, r in enumerate(pending_rigs))
    seen = {target, *running}
    for i, obs in enumerate(history):
        if obs.status == TrialStatus.COMPLETED:
            seen.add(_rig_name(obs.rig, f"history[{i}].rig", True))
    names = sorted(n for n in seen if n is not None)
    return RigCodes(((None,) if None in seen else ()) + tuple(names), target, running)


def _matern(batch_shape: torch.Size, ard_num_dims: int, active_dims: list[int]) -> Kernel:
    # The single-rig GP's continuous kernel (get_matern_kernel_with_gamma_prior's base).
    from gpytorch.kernels import MaternKernel
    from gpytorch.priors import GammaPrior

    return MaternKernel(
        nu=2.5,
        ard_num_dims=ard_num_dims,
        active_dims=active_dims,
        batch_shape=batch_shape,
        lengthscale_prior=GammaPrior(3.0, 6.0),
    )


def build_rig_gp(x: NDArray[np.float64], y: NDArray[np.float64]) -> MixedSingleTaskGP:
    """An unfitted GP on ``(n, 3)`` inputs (unit-box setting, rig code) and ``(n,)`` outcomes."""
    from botorch.models import MixedSingleTaskGP
    from botorch.models.transforms.outcome import Standardize
    from botorch.models.utils.gpytorch_modules import get_gaussian_likelihood_with_gamma_prior

    from orchestrator.optimiser.model import DTYPE

    train_x = torch.as_tensor(x, dtype=DTYPE)
    if train_x.ndim != 2 or train_x.shape[-1] != 3:
        raise ValueError(f"the rig model takes (n, 3) inputs, got {tuple(train_x.shape)}")
    return MixedSingleTaskGP(
        train_x,
        torch.as_tensor(y, dtype=DTYPE).reshape(-1, 1),
        cat_dims=[RIG_DIM],
        cont_kernel_factory=_matern,
        likelihood=get_gaussian_likelihood_with_gamma_prior(),
        outcome_transform=Standardize(m=1),
    )
