"""A twin's landscape as a second task of the GP: the prior of ``optimiser.prior``.

The campaign's trials are task 0 (the rig); the twin's noise-free objective on a fixed design
of settings (computed once per campaign, orchestrator/campaign/twin_prior.py) is task 1. The
model is BoTorch's ``MultiTaskGP`` on ``(f_unit, A_unit, task)``: the single-rig GP's Matern
5/2 kernel (same Gamma(3, 6) lengthscale prior) times BoTorch's ``PositiveIndexKernel`` over
the two tasks, whose fitted task covariance ``B`` gives the inter-task correlation
``rho = B01 / sqrt(B00 B11)`` (non-negative by construction: a twin whose landscape runs
against the rig's is learned as uncorrelated, not as a mirror). The mean is one constant,
the likelihood the single-rig GP's (one homoskedastic noise), the outcome one ``Standardize``
over both tasks, so the cached exact posterior of the search (predictive.py) serves it seen
at task 0, exactly as it serves the rig model seen at one rig.

**The guard.** Where ``rho < min_correlation`` (default ``MIN_CORRELATION`` = 0.5) or the
multi-task fit fails, the proposal is the plain GP's. Why 0.5: conditioning the rig's task on
a twin value at the same setting removes at most ``rho**2`` of its prior variance; below
``rho = 0.5`` that is under a quarter, so the twin's points carry little information about
the rig while the shared mean and lengthscales still pull the rig's posterior towards the
twin's shape: the plain GP is the safer model. A landscape without structure on the design
(values shuffled, a twin that diverged) leaves the correlation unidentified, at the task
prior's mode (0.75): so the guard also fits a plain GP to the twin's values alone, once, and
refuses a twin whose fitted noise is over ``MAX_TWIN_NOISE_FRACTION`` of its variance (the
twin is noise-free: a smooth landscape fits with almost none). The proposal's
``hyperparameters["prior"]`` says which model was used (``"multitask"`` or ``"plain"``), the
correlation (None when the fit failed), the twin's noise fraction, its name, its number of
design points and the digest of its values.

The EI incumbent is the best posterior mean at the *rig's* observed settings only
(:class:`PriorPosterior`): a twin value is a prediction, not a measurement.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from numpy.typing import NDArray

from orchestrator.optimiser import model as gp
from orchestrator.optimiser.predictive import CachedPosterior

if TYPE_CHECKING:
    from botorch.models import MultiTaskGP, SingleTaskGP

# Below this inter-task correlation the proposal falls back to the plain GP (module doc).
MIN_CORRELATION = 0.5
# Above this fraction of the twin's variance fitted as noise, its landscape has no structure.
MAX_TWIN_NOISE_FRACTION = 0.2
RIG_TASK = 0.0
TWIN_TASK = 1.0
TASK_DIM = 2


@dataclass(frozen=True)
class TaskPrior:
    """The twin's objective on its design: ``x_unit`` ``(N, 2)`` unit-box settings and
    ``values`` ``(N,)`` in the objective's own sign (the proposer negates for minimising)."""

    name: str
    x_unit: NDArray[np.float64]
    values: NDArray[np.float64]
    min_correlation: float = MIN_CORRELATION
    digest: str = ""  # a fingerprint of the values, stored with each proposal

    def __post_init__(self) -> None:
        x = np.asarray(self.x_unit, dtype=np.float64)
        y = np.asarray(self.values, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != 2 or len(x) != len(y) or len(y) < 2:
            raise ValueError(
                f"a twin prior needs (N, 2) settings and N values, N >= 2; got "
                f"{x.shape} and {y.shape}"
            )
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
            raise ValueError("a twin prior's settings and values must be finite")
        if not 0.0 <= self.min_correlation <= 1.0:
            raise ValueError(f"min_correlation must be in [0, 1], got {self.min_correlation!r}")

    @functools.cached_property
    def noise_fraction(self) -> float:
        """Noise / (noise + signal) of a plain GP on the twin's values alone (seeded)."""
        with torch.random.fork_rng():
            torch.manual_seed(0)
            model, _ = gp.fit(self.x_unit, self.values)
        noise = float(model.likelihood.noise.detach().reshape(-1)[0])
        signal = float(model.covar_module.outputscale.detach())
        return noise / (noise + signal)

    def fit(
        self,
        x_unit: NDArray[np.float64],
        y: NDArray[np.float64],
        x_pending_unit: NDArray[np.float64],
        warm: dict[str, Any],
        fit_subset: int,
        maximize: bool,
    ) -> tuple[SingleTaskGP, SingleTaskGP, float, dict[str, Any]]:
        """:func:`fit_objective` with this prior."""
        return fit_objective(self, x_unit, y, x_pending_unit, warm, fit_subset, maximize)

    def posterior(
        self, hp: dict[str, Any], code: float | None
    ) -> tuple[float | None, type[CachedPosterior]]:
        """(task code, posterior class) for the proposal's model (``hp`` its hyperparameters)."""
        if uses_task_model(hp):
            return RIG_TASK, PriorPosterior
        return code, CachedPosterior


def build_task_gp(x: NDArray[np.float64], y: NDArray[np.float64]) -> MultiTaskGP:
    """An unfitted two-task GP on ``(n, 3)`` inputs (unit-box setting, task) and ``(n,)``."""
    from botorch.models import MultiTaskGP
    from botorch.models.transforms.outcome import Standardize
    from botorch.models.utils.gpytorch_modules import get_gaussian_likelihood_with_gamma_prior
    from gpytorch.kernels import MaternKernel
    from gpytorch.means import ConstantMean
    from gpytorch.priors import GammaPrior

    train_x = torch.as_tensor(x, dtype=gp.DTYPE)
    if train_x.ndim != 2 or train_x.shape[-1] != 3:
        raise ValueError(f"the twin-prior model takes (n, 3) inputs, got {tuple(train_x.shape)}")
    kernel = MaternKernel(nu=2.5, ard_num_dims=2, lengthscale_prior=GammaPrior(3.0, 6.0))
    return MultiTaskGP(
        train_x,
        torch.as_tensor(y, dtype=gp.DTYPE).reshape(-1, 1),
        task_feature=TASK_DIM,
        mean_module=ConstantMean(),
        covar_module=kernel,
        likelihood=get_gaussian_likelihood_with_gamma_prior(),
        outcome_transform=Standardize(m=1),
        all_tasks=[0, 1],
    )


def task_correlation(model: Any) -> float:
    """The fitted correlation between the rig's task and the twin's."""
    index_kernel = model.covar_module.kernels[1]
    b = index_kernel.covar_matrix.detach()
    b = b.to_dense() if hasattr(b, "to_dense") else b
    return float(b[0, 1] / torch.sqrt(b[0, 0] * b[1, 1]))


def with_tasks(x_unit: NDArray[np.float64], task: float) -> NDArray[np.float64]:
    """``(n, 2)`` settings with the task as a third column."""
    x = np.asarray(x_unit, dtype=np.float64).reshape(-1, 2)
    return np.hstack([x, np.full((len(x), 1), task)])


def fit_objective(
    prior: TaskPrior,
    x_unit: NDArray[np.float64],
    y: NDArray[np.float64],
    x_pending_unit: NDArray[np.float64],
    warm: dict[str, Any],
    fit_subset: int,
    maximize: bool,
) -> tuple[SingleTaskGP, SingleTaskGP, float, dict[str, Any]]:
    """The proposer's objective model with the prior: (observed, believing pending, fit
    seconds, hyperparameters with ``prior``), the multi-task GP or the plain one (guard)."""
    from orchestrator.optimiser import pending as believer

    twin_y = prior.values if maximize else -prior.values
    xs = np.vstack([with_tasks(x_unit, RIG_TASK), with_tasks(prior.x_unit, TWIN_TASK)])
    ys = np.concatenate([np.asarray(y, dtype=np.float64), twin_y])
    record: dict[str, Any] = {"twin": prior.name, "points": len(prior.values)}
    if prior.digest:
        record["digest"] = prior.digest
    fit_s = 0.0
    correlation: float | None = None
    try:
        # A subset fit would pick rows by index across both tasks: fit on everything.
        subset = max(fit_subset, len(ys))
        build: Any = build_task_gp  # a MultiTaskGP where gp.fit is typed for SingleTaskGP
        model, fit_s = gp.fit(xs, ys, warm.get("objective"), subset, build)
        correlation = task_correlation(model)
    except (RuntimeError, ValueError):  # a failed fit (e.g. a non-PSD matrix): the guard
        model = None
    if correlation is not None and not math.isfinite(correlation):
        correlation = None
    record["noise_fraction"] = prior.noise_fraction
    smooth = prior.noise_fraction <= MAX_TWIN_NOISE_FRACTION
    if (
        model is not None
        and correlation is not None
        and correlation >= prior.min_correlation
        and smooth
    ):
        record.update(model="multitask", correlation=correlation)
        hp: dict[str, Any] = {"objective": gp.hyperparameters(model), "prior": record}
        believed = believer.believe(model, with_tasks(x_pending_unit, RIG_TASK))
        return model, believed, fit_s, hp
    plain, plain_s = gp.fit(x_unit, y, warm.get("objective"), fit_subset)
    record.update(model="plain", correlation=correlation)
    hp = {"objective": gp.hyperparameters(plain), "prior": record}
    return plain, believer.believe(plain, x_pending_unit), fit_s + plain_s, hp


def uses_task_model(hp: dict[str, Any]) -> bool:
    """Whether a proposal's objective model is the multi-task one (``fit_objective``)."""
    prior = hp.get("prior")
    return isinstance(prior, dict) and prior.get("model") == "multitask"


class PriorPosterior(CachedPosterior):
    """The multi-task GP's cached posterior at the rig's task, whose ``train_inputs`` (what
    the EI incumbent looks at) are the rig's observed settings only."""

    def __init__(
        self,
        gp_model: SingleTaskGP,
        signal_variance_factor: float = 1.0,
        rig_code: float | None = RIG_TASK,
    ) -> None:
        super().__init__(gp_model, signal_variance_factor, RIG_TASK)
        rig_rows = gp_model.train_inputs[0][..., TASK_DIM] == RIG_TASK
        self.train_inputs = (self.train_inputs[0][rig_rows],)
        self.train_targets = gp_model.train_targets[rig_rows]
