"""The proposer over the wave's mixed space: the next (f, A, offset, shape, rise fraction).

A pure function of (seed, history), as the (f, A) proposer: the initial design is a
scrambled Sobol sequence over the space's box and its shapes, kept where feasible; then a
BoTorch ``MixedSingleTaskGP`` (the shape a categorical input) and log expected improvement,
maximised by BoTorch's ``optimize_acqf_mixed`` over the shapes (and any set-valued axis),
with the file's linear constraints as ``inequality_constraints`` and the speed limit of
each shape, ``k(shape, r) * A * f <= v``, as a nonlinear inequality constraint. Every
point proposed, in either phase, is checked by :meth:`WaveSpace.feasible` (the rig's own
speed test, the constraints on the values proposed); a refined point that fails it is
replaced by the best feasible raw candidate, so no proposal breaks a limit.
"""

from __future__ import annotations

import itertools
import time
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from botorch.exceptions.errors import CandidateGenerationError
from numpy.typing import NDArray

from drivers.waveform import SHAPES
from orchestrator.optimiser.proposer import _deterministic, derive_seed
from orchestrator.optimiser.types import Observation, Proposal, SearchExhausted
from orchestrator.optimiser.wave_space import WaveSpace, feasible_candidates
from orchestrator.trial_state import TrialStatus

DTYPE = torch.float64
# The speed limit the search keeps to, as a share of the rig's: room for the float32 wire.
SPEED_MARGIN = 1.0 - 1e-6
# L-BFGS-B iterations of the hyperparameters' fit and SLSQP's of each acquisition search:
# the mixed kernel costs ~20 ms a step on a loaded 2-core machine.
FIT_MAXITER = 100
SEARCH_MAXITER = 30
# How far the initial design reads its Sobol sequence: 4096 points, then longer draws.
DESIGN_POINTS = (4096, 16384, 65536)


class WaveProposer:
    """Proposes the next wave of a campaign whose space has offset, shape or rise fraction."""

    acquisition = "log_ei"

    def __init__(
        self,
        space: WaveSpace,
        initial_design: int = 4,
        seed: int = 0,
        maximize: bool = True,
        protocol_offset_deg: float = 0.0,
        raw_samples: int = 256,
        num_restarts: int = 3,
    ) -> None:
        if initial_design < 0 or raw_samples < 1 or num_restarts < 0:
            raise ValueError("initial_design >= 0, raw_samples >= 1, num_restarts >= 0 required")
        self.space = space
        self.initial_design = int(initial_design)
        self.seed = int(seed)
        self.maximize = bool(maximize)
        self.protocol_offset_deg = float(protocol_offset_deg)
        self.raw_samples = int(raw_samples)
        self.num_restarts = int(num_restarts)

    # ------------------------------------------------------------------ public
    def propose(
        self,
        history: Sequence[Observation],
        warm_start: dict[str, Any] | None = None,
        pending: Sequence[Any] = (),
        **_rigs: Any,
    ) -> Proposal:
        """The next wave. ``pending``: the waves other rigs run now (``Setting`` with their
        offset, shape and rise fraction): never proposed again while they run, and in the
        model phase each is believed at the model's mean (the kriging believer), so a
        proposal goes where the running ones will not tell. ``warm_start`` is not used (the
        mixed kernel is fitted cold)."""
        t0 = time.perf_counter()
        completed = [o for o in history if o.status == TrialStatus.COMPLETED]
        abandoned = [o.setting for o in history if o.status == TrialStatus.ABANDONED]
        n = len(completed)
        base: dict[str, Any] = {"acquisition": self.acquisition, "n_observations": n}
        done = [self.space.point(o.setting, self.protocol_offset_deg) for o in history]
        running = [self.space.point(s, self.protocol_offset_deg) for s in pending]
        done += running
        if n < max(2, self.initial_design):
            x, code = self._initial(done, abandoned)
            return Proposal(
                setting=self.space.setting(x, code),
                phase="initial",
                generation_seconds=time.perf_counter() - t0,
                seed=self.seed,
                **base,
            )
        with _deterministic(derive_seed(self.seed, n, 2)):
            x, code, value, fit_s = self._model_point(completed, abandoned, n, running)
        return Proposal(
            setting=self.space.setting(x, code),
            phase="model",
            acquisition_value=value,
            fit_seconds=fit_s,
            generation_seconds=time.perf_counter() - t0 - fit_s,
            seed=self.seed,
            **base,
        )

    # ------------------------------------------------------------------ candidates
    def _initial(
        self, done: Sequence[tuple[list[float], int]], abandoned: Sequence[Any]
    ) -> tuple[NDArray[np.float64], int]:
        tried = [(self.space.to_unit(p), c) for p, c in done]
        # One Sobol sequence, read further only when its feasible points so far are all tried
        # (a feasible set of a few parts in a thousand): a longer draw keeps the same prefix,
        # so every design that fits in the first 4096 points is what it always was.
        for count in DESIGN_POINTS:
            x, codes = feasible_candidates(
                self.space, derive_seed(self.seed, 0, 0), count, abandoned
            )
            for xi, ci in zip(x, codes, strict=True):
                u = self.space.to_unit(xi)
                if not any(c == ci and np.allclose(u, t, atol=1e-9) for t, c in tried):
                    return xi, int(ci)
        raise SearchExhausted("no feasible wave left in the initial design")

    # ------------------------------------------------------------------ model phase
    def _model_point(
        self,
        completed: Sequence[Observation],
        abandoned: Sequence[Any],
        n: int,
        running: Sequence[tuple[list[float], int]] = (),
    ) -> tuple[NDArray[np.float64], int, float, float]:
        from botorch.acquisition import LogExpectedImprovement
        from botorch.fit import fit_gpytorch_mll
        from botorch.models import MixedSingleTaskGP
        from botorch.models.transforms.outcome import Standardize
        from gpytorch.mlls import ExactMarginalLogLikelihood

        pts = [self.space.point(o.setting, self.protocol_offset_deg) for o in completed]
        train_x = torch.as_tensor([[*self.space.to_unit(p), float(c)] for p, c in pts], dtype=DTYPE)
        y = np.array([o.value for o in completed], dtype=np.float64)
        train_y = torch.as_tensor(y if self.maximize else -y, dtype=DTYPE).reshape(-1, 1)
        model = MixedSingleTaskGP(
            train_x, train_y, cat_dims=[4], outcome_transform=Standardize(m=1)
        )
        t_fit = time.perf_counter()
        with warnings.catch_warnings(record=True):
            fit_gpytorch_mll(
                ExactMarginalLogLikelihood(model.likelihood, model),
                optimizer_kwargs={"options": {"maxiter": FIT_MAXITER}},
            )
        fit_s = time.perf_counter() - t_fit
        best_f = train_y.max()
        believer: Any = model
        if running:
            # The kriging believer: each running wave as if it had measured the model's mean
            # there (the fitted hyperparameters kept), so EI near it is spent.
            run_x = torch.as_tensor(
                [[*self.space.to_unit(p), float(c)] for p, c in running], dtype=DTYPE
            )
            with torch.no_grad():
                believed = model.posterior(run_x).mean
                believer = model.condition_on_observations(run_x, believed)
        acqf = LogExpectedImprovement(believer, best_f=best_f)
        raw_x, raw_codes = feasible_candidates(
            self.space, derive_seed(self.seed, n, 3), self.raw_samples, abandoned
        )
        if len(raw_x) == 0:
            raise SearchExhausted("no feasible wave outside the abandoned settings")
        raw_v = self._evaluate(acqf, raw_x, raw_codes)
        best = int(np.argmax(raw_v))
        x, code, value = raw_x[best], int(raw_codes[best]), float(raw_v[best])
        refined = self._refine(acqf, raw_x, raw_codes, raw_v)
        if refined is not None:
            rx, rc = refined
            if bool(self.space.feasible(rx[None, :], [rc], abandoned)[0]):
                rv = float(self._evaluate(acqf, rx[None, :], np.array([rc]))[0])
                if rv > value:
                    x, code, value = rx, rc, rv
        return x, code, value, fit_s

    def _evaluate(
        self, acqf: Any, x: NDArray[np.float64], codes: NDArray[np.int64]
    ) -> NDArray[np.float64]:
        u = np.column_stack([self.space.to_unit(x), codes.astype(np.float64)])
        with torch.no_grad():
            return acqf(torch.as_tensor(u, dtype=DTYPE).unsqueeze(-2)).numpy()

    def _refine(
        self,
        acqf: Any,
        raw_x: NDArray[np.float64],
        raw_codes: NDArray[np.int64],
        raw_v: NDArray[np.float64],
    ) -> tuple[NDArray[np.float64], int] | None:
        """BoTorch's mixed optimisation from the best raw candidates of each fixed part."""
        from botorch.optim import optimize_acqf_mixed

        fixed, starts = self._fixed_features(raw_x, raw_codes, raw_v)
        if not fixed or self.num_restarts == 0:
            return None

        def initial(*_args: Any, fixed_features: dict[int, float] | None = None, **_kw: Any) -> Any:
            return starts[_key(fixed_features or {})]

        try:
            with warnings.catch_warnings(record=True):
                z, _ = optimize_acqf_mixed(
                    acqf,
                    bounds=torch.tensor([[0.0] * 5, [1.0] * 5], dtype=DTYPE),
                    q=1,
                    num_restarts=self.num_restarts,
                    raw_samples=self.raw_samples,
                    fixed_features_list=fixed,
                    inequality_constraints=self._linear_constraints() or None,
                    nonlinear_inequality_constraints=self._speed_constraints(),
                    ic_generator=initial,
                    options={"maxiter": SEARCH_MAXITER},
                )
        except (RuntimeError, ValueError, CandidateGenerationError):
            return None  # a failed local search keeps the raw candidate
        u = z.detach().reshape(-1).numpy()
        x = self.space.bounds[0] + u[:4] * (self.space.bounds[1] - self.space.bounds[0])
        return self._snap(x), round(u[4])

    def _fixed_features(
        self, raw_x: NDArray[np.float64], raw_codes: NDArray[np.int64], raw_v: NDArray[np.float64]
    ) -> tuple[list[dict[int, float]], dict[tuple[Any, ...], Any]]:
        """One fixed part per shape and set value with feasible raw candidates, and the best
        few of those candidates (unit box, ``(restarts, 1, 5)``) as its starts."""
        lo, hi = self.space.bounds
        pinned = {i: 0.5 for i in range(4) if hi[i] <= lo[i]}
        axes = self.space.set_axes()
        fixed: list[dict[int, float]] = []
        starts: dict[tuple[Any, ...], Any] = {}
        asym = SHAPES.index("asymmetric")
        neutral = float(self.space.to_unit([0, 0, 0, self.space.neutral_rise])[3])
        for code, *values in itertools.product(self.space.shape_codes, *[v for _, v in axes]):
            rows = raw_codes == code
            part = {4: float(code), **pinned}
            if code != asym:
                part[3] = neutral  # the rise fraction means nothing to the other shapes
            for (i, _), v in zip(axes, values, strict=True):
                rows &= np.isclose(raw_x[:, i], v)
                part[i] = float((v - lo[i]) / (hi[i] - lo[i])) if hi[i] > lo[i] else 0.5
            if not np.any(rows):
                continue
            order = np.argsort(-raw_v[rows], kind="stable")[: self.num_restarts]
            u = np.column_stack([self.space.to_unit(raw_x[rows]), raw_codes[rows]])[order]
            fixed.append(part)
            starts[_key(part)] = torch.as_tensor(u, dtype=DTYPE).unsqueeze(-2)
        return fixed, starts

    def _linear_constraints(self) -> list[tuple[torch.Tensor, torch.Tensor, float]]:
        """``A x <= b`` in the unit box as BoTorch's ``sum(c * u[i]) >= rhs`` rows."""
        a, b = self.space.linear
        lo, hi = self.space.bounds
        span = hi - lo
        out = []
        for row, bound in zip(a, b, strict=True):
            coef = -row * span
            idx = [i for i in range(4) if coef[i] != 0.0]
            if not idx:
                continue  # pinned variables only: feasible() decides it
            rhs = -(bound - float(row @ lo)) + 1e-7 * max(1.0, abs(bound))
            out.append(
                (
                    torch.tensor(idx, dtype=torch.long),
                    torch.as_tensor(coef[idx], dtype=DTYPE),
                    float(rhs),
                )
            )
        return out

    def _speed_constraints(self) -> list[tuple[Any, bool]] | None:
        """``v * m - k(shape, r) A f >= 0`` (deg/s) on a unit-box point; None without a limit."""
        v = self.space.base.max_speed_deg_s
        if v is None:
            return None
        lo = torch.as_tensor(self.space.bounds[0], dtype=DTYPE)
        span = torch.as_tensor(self.space.bounds[1] - self.space.bounds[0], dtype=DTYPE)
        limit = v * SPEED_MARGIN
        sine, asym = SHAPES.index("sine"), SHAPES.index("asymmetric")

        def speed(u: torch.Tensor) -> torch.Tensor:
            x = lo + u[..., :4] * span
            fa = x[..., 0] * x[..., 1]
            r = x[..., 3]
            code = torch.round(u[..., 4])
            edge = torch.minimum(r, 1.0 - r) - 1e-5  # the firmware's rise step, and more
            k = torch.where(code == sine, 2.0 * torch.pi, 4.0)
            return torch.where(code == asym, limit * edge - 2.0 * fa, limit - k * fa)

        return [(speed, True)]

    def _snap(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """Clip to the box and snap set axes (the optimiser's point before the checks)."""
        lo, hi = self.space.bounds
        return self.space.from_unit(self.space.to_unit(np.clip(x, lo, hi)))


def _key(part: dict[int, float]) -> tuple[Any, ...]:
    return tuple(sorted((k, round(v, 9)) for k, v in part.items()))
