"""The proposer of a campaign with several objectives or outcome constraints.

Everything but the model phase is the one-objective :class:`Proposer`'s (the initial design,
random, seeds from ``(seed, len(history))``, the search over the feasible box, the pending
settings kept apart), so a resume is exact in the same way. The model phase fits one GP per
outcome (each objective, maximised: a minimised one enters negated; then each constrained
metric) on the completed trials' ``Observation.outcomes``, and maximises a registered
outcome acquisition (``qlognehvi`` for two or more objectives, ``qlognei`` for one):
Monte-Carlo, with a seeded Sobol sampler, the constraints as BoTorch's ``constraints=``
callables (feasibility-weighted) and pending settings as ``X_pending``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch import Tensor

from orchestrator.optimiser import model as gp
from orchestrator.optimiser.acquisitions import load
from orchestrator.optimiser.acquisitions._outcomes import OutcomeAcquisition, OutcomeProblem
from orchestrator.optimiser.proposer import Proposer, _ProposalBase, derive_seed
from orchestrator.optimiser.space import SearchSpace, Setting
from orchestrator.optimiser.types import Observation, Proposal

if TYPE_CHECKING:
    from botorch.models import ModelListGP

    from orchestrator.optimiser.rigs_model import RigCodes

MC_SAMPLES = 128
# The (f, A) proposer's 512 raw candidates are kept: 128 (a third of the CPU) covered less of
# the true front in bench_peers (hypervolume at 10/20/30 trials 0.659/0.896/0.965 against
# 0.688/0.919/0.969, Dragon Skin TWI + thrust, 10 seeds).


@dataclass(frozen=True)
class OutcomeSpec:
    """What the outcome proposer models, in the order of ``Observation.outcomes``.

    Attributes:
        maximize: one flag per objective (the first ``len(maximize)`` outcomes).
        references: the hypervolume reference point per objective (SI, the objective's own
            sense), None where the proposer infers it from the observed front.
        bounds: (lower, upper) SI bounds per constrained outcome (after the objectives),
            ``-inf``/``inf`` for an open side.
    """

    maximize: tuple[bool, ...]
    references: tuple[float | None, ...] = ()
    bounds: tuple[tuple[float, float], ...] = ()

    @property
    def n_objectives(self) -> int:
        return len(self.maximize)

    @property
    def n_outcomes(self) -> int:
        return len(self.maximize) + len(self.bounds)

    def signed(self, y: np.ndarray) -> np.ndarray:
        """``(n, n_outcomes)`` values with each minimised objective negated."""
        out = np.array(y, dtype=np.float64, copy=True)
        for j, up in enumerate(self.maximize):
            if not up:
                out[:, j] = -out[:, j]
        return out

    def constraints(self) -> list[Callable[[Tensor], Tensor]]:
        """BoTorch constraint callables, feasible where ``<= 0`` (one per finite bound)."""
        out: list[Callable[[Tensor], Tensor]] = []
        for i, (lo, hi) in enumerate(self.bounds):
            col = self.n_objectives + i
            if math.isfinite(hi):
                out.append(_above(col, hi))
            if math.isfinite(lo):
                out.append(_below(col, lo))
        return out


def _above(col: int, bound: float) -> Callable[[Tensor], Tensor]:
    """Outcome ``col`` above ``bound`` is infeasible (positive)."""
    return lambda z: z[..., col] - bound


def _below(col: int, bound: float) -> Callable[[Tensor], Tensor]:
    """Outcome ``col`` below ``bound`` is infeasible (positive)."""
    return lambda z: bound - z[..., col]


class OutcomeProposer(Proposer):
    """:class:`Proposer` whose model phase optimises several outcomes (see the module).

    Args:
        space: the search space.
        spec: the objectives and constrained outcomes (:class:`OutcomeSpec`).
        acquisition: ``qlognehvi``, ``qlognei`` or ``random``.
        **kwargs: the :class:`Proposer` options (``rig_input`` is refused).
    """

    # A Monte-Carlo acquisition's tensors grow with candidates x samples x front cells: in
    # chunks of 32 they stay in cache (one proposal at 25 trials: 2.0 CPU s against 3.0 in
    # chunks of 2048, the same point; a candidate's value agrees to 1e-10 whatever its chunk).
    evaluate_chunk = 32

    def __init__(
        self, space: SearchSpace, spec: OutcomeSpec, acquisition: str, **kwargs: Any
    ) -> None:
        if kwargs.get("rig_input"):
            raise ValueError("rigs.differ is not supported with objectives: or constraints:")
        if acquisition not in ("qlognehvi", "qlognei", "random"):
            raise ValueError(
                f"acquisition must be qlognehvi, qlognei or random, got {acquisition!r}"
            )
        kwargs.pop("maximize", None)
        # ``maximize`` is the first objective's (read by the best by the model, which models
        # that objective alone); the model phase below signs each outcome itself.
        super().__init__(space, acquisition=acquisition, maximize=spec.maximize[0], **kwargs)
        self.spec = spec
        chosen = self.model_acquisition
        if isinstance(chosen, OutcomeAcquisition) and not (
            chosen.min_objectives <= spec.n_objectives <= chosen.max_objectives
        ):
            raise ValueError(
                f"acquisition {acquisition!r} takes {chosen.min_objectives} to "
                f"{chosen.max_objectives} objectives, got {spec.n_objectives}"
            )

    def _model_proposal(
        self,
        completed: Sequence[Observation],
        abandoned: Sequence[Setting],
        warm_start: dict[str, Any] | None,
        n: int,
        t0: float,
        base: _ProposalBase,
        pending: Sequence[Setting] = (),
        rigs: RigCodes | None = None,
    ) -> Proposal:
        from botorch.sampling import SobolQMCNormalSampler

        from orchestrator.optimiser import pending as believer

        chosen = self.model_acquisition
        assert isinstance(chosen, OutcomeAcquisition)
        x_unit, y = self._outcomes(completed)
        model, fit_s, hp = self._fit(x_unit, y, warm_start or {})
        x_base = torch.as_tensor(x_unit, dtype=gp.DTYPE)
        x_pending = (
            torch.as_tensor(believer.unit(self.space, pending), dtype=gp.DTYPE) if pending else None
        )
        ref = self._reference(y) if self.spec.n_objectives > 1 else None
        if ref is not None:
            hp["reference_point"] = ref.tolist()
        sampler = SobolQMCNormalSampler(
            sample_shape=torch.Size([MC_SAMPLES]), seed=derive_seed(self.seed, n, 4)
        )
        problem = OutcomeProblem(
            model, x_base, self.spec.n_objectives, self.spec.constraints(), ref, x_pending, sampler
        )
        acqf = believer.excluding(chosen.build_outcomes(problem), self.space, pending)
        x, value = self._maximise(acqf, abandoned, derive_seed(self.seed, n, 3))
        setting = self._finalise(x)
        mean, std = self._first_objective(model, setting)
        return Proposal(
            setting=setting,
            phase="model",
            acquisition_value=value,
            posterior_mean=mean,
            posterior_std=std,
            fit_seconds=fit_s,
            generation_seconds=time.perf_counter() - t0 - fit_s,
            hyperparameters=hp,
            **base,
        )

    def _outcomes(self, completed: Sequence[Observation]) -> tuple[np.ndarray, np.ndarray]:
        """Unit-box settings and the signed ``(n, n_outcomes)`` outcomes."""
        rows = []
        for i, o in enumerate(completed):
            if o.outcomes is None or len(o.outcomes) != self.spec.n_outcomes:
                raise ValueError(
                    f"history[{i}]: a completed observation needs outcomes with "
                    f"{self.spec.n_outcomes} values, got {o.outcomes!r}"
                )
            rows.append(o.outcomes)
        x = np.array([[o.frequency_hz, o.amplitude_deg] for o in completed], dtype=np.float64)
        return self.space.to_unit(x), self.spec.signed(np.array(rows, dtype=np.float64))

    def _fit(
        self, x_unit: np.ndarray, y: np.ndarray, warm: dict[str, Any]
    ) -> tuple[ModelListGP, float, dict[str, Any]]:
        """One GP per outcome (warm-started from the stored ones), as a ``ModelListGP``."""
        from botorch.models import ModelListGP

        stored = warm.get("outcomes")
        models, hps, fit_s = [], [], 0.0
        for j in range(y.shape[1]):
            start = stored[j] if isinstance(stored, list) and len(stored) == y.shape[1] else None
            m, s = gp.fit(x_unit, y[:, j], start, self.fit_subset)
            models.append(m)
            hps.append(gp.hyperparameters(m))
            fit_s += s
        return ModelListGP(*models), fit_s, {"outcomes": hps}

    def _reference(self, y: np.ndarray) -> Tensor:
        """The reference point: the file's where given (signed), else BoTorch's inference
        from the observed Pareto front (``infer_reference_point``: the nadir less 10 % of
        the front's range)."""
        from botorch.utils.multi_objective.hypervolume import infer_reference_point
        from botorch.utils.multi_objective.pareto import is_non_dominated

        k = self.spec.n_objectives
        objs = torch.as_tensor(y[:, :k], dtype=gp.DTYPE)
        inferred = infer_reference_point(objs[is_non_dominated(objs)])
        ref = inferred.clone()
        for j, (given, up) in enumerate(
            zip(self.spec.references, self.spec.maximize, strict=False)
        ):
            if given is not None:
                ref[j] = given if up else -given
        return ref

    def _first_objective(self, model: ModelListGP, setting: Setting) -> tuple[float, float]:
        """The first objective's posterior mean (its own sense) and std at ``setting``."""
        xu = torch.as_tensor(
            self.space.to_unit(np.array([[setting.frequency_hz, setting.amplitude_deg]])),
            dtype=gp.DTYPE,
        )
        with torch.no_grad():
            first: Any = model.models[0]
            post = first.posterior(xu)
        mean = float(post.mean.reshape(()))
        std = float(post.variance.clamp_min(0).sqrt().reshape(()))
        return (mean if self.spec.maximize[0] else -mean), std


def build_outcome_proposer(
    space: SearchSpace, spec: OutcomeSpec, acquisition: str, **kwargs: Any
) -> OutcomeProposer:
    """:class:`OutcomeProposer` (the acquisition checked against the registry first)."""
    if acquisition != "random":
        load(acquisition)
    return OutcomeProposer(space, spec, acquisition, **kwargs)
