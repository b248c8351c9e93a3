"""The proposer: the next (f, A) as a pure function of (seed, history[, warm start]).

Each call builds everything from its arguments: the model is refitted from the history,
optionally starting from hyperparameters the caller kept from the previous proposal. Nothing
is remembered between calls, so a resumed campaign proposes exactly what the uninterrupted
one would have. Randomness (Sobol scrambling, raw candidates, the fitting's restarts) comes
from seeds derived from ``(seed, len(history))``; torch runs single-threaded, in float64,
with exact Cholesky solves, inside a forked RNG, so neither the caller's thread count nor its
global RNG state can change a proposal.
"""

from __future__ import annotations

import contextlib
import math
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from typing import TYPE_CHECKING, Any, TypedDict

import numpy as np
import torch
from numpy.typing import NDArray

from orchestrator.optimiser import acquisition as acq
from orchestrator.optimiser import model as gp
from orchestrator.optimiser.acquisitions import (
    ACQUISITIONS,
    PLAN_ACQUISITIONS,
    ModelAcquisition,
    load,
)
from orchestrator.optimiser.design import (
    design_candidates,
    enumerate_feasible,
    same_setting,
    sobol_points,
)
from orchestrator.optimiser.predictive import CachedPosterior
from orchestrator.optimiser.space import Choice, SearchSpace, Setting, from_box, from_unit
from orchestrator.optimiser.types import (  # re-exported: their home before types.py
    STATUSES,
    Observation,
    Phase,
    Proposal,
    SearchExhausted,
    Status,
)
from orchestrator.trial_state import TrialStatus

if TYPE_CHECKING:
    from botorch.models import SingleTaskGP

    from orchestrator.optimiser.rigs_model import RigCodes
    from orchestrator.optimiser.task_prior import TaskPrior

# bayesopt's expected-improvement-plus retries at most five times.
MAX_OVEREXPLOIT_RETRIES = 5


class _ProposalBase(TypedDict):
    """The fields every proposal of one call shares (passed on as keyword arguments)."""

    acquisition: str
    n_observations: int
    seed: int


def derive_seed(seed: int, n: int, stream: int) -> int:
    """An independent 32-bit seed for one purpose (stream) at one history length."""
    return int(np.random.SeedSequence([seed, n, stream]).generate_state(1)[0])


@contextlib.contextmanager
def _deterministic(seed: int) -> Iterator[None]:
    import gpytorch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with (
            torch.random.fork_rng(),
            gpytorch.settings.max_cholesky_size(10**6),
            gpytorch.settings.fast_pred_var(False),
        ):
            torch.manual_seed(seed)
            yield
    finally:
        torch.set_num_threads(threads)


class Proposer:
    """Proposes the next setting for a campaign.

    ``acquisition``: ``ei_plus`` (default, bayesopt's expected-improvement-plus),
    ``ei_per_second_plus``, ``log_ei``, ``ucb`` (the model acquisitions, one class each in
    orchestrator/optimiser/acquisitions/), ``random`` or ``grid`` (``grid`` is a list of
    settings tried in order; without one, a 7 x 3 sweep of the space).

    ``rig_input`` (campaign ``rigs.differ``): the model takes the rig as a categorical input
    and each proposal is for the rig ``propose`` is given (orchestrator/optimiser/
    rigs_model.py). False: one model for all rigs, ``Observation.rig`` and the rig keywords
    of ``propose`` ignored, proposals exactly as without them.
    ``prior`` (``optimiser.prior``): a twin's landscape as a second task of the model, with
    a correlation guard (task_prior.py); None: exactly as without it.
    """

    def __init__(
        self,
        space: SearchSpace,
        acquisition: str = "ei_plus",
        exploration_ratio: float = 0.8,
        initial_design: int = 4,
        seed: int = 0,
        maximize: bool = True,
        grid: Sequence[Setting] | None = None,
        ucb_beta: float = 2.0,
        raw_samples: int = 512,
        num_restarts: int = 4,
        fit_subset: int = gp.FIT_SUBSET,
        rig_input: bool = False,
        prior: TaskPrior | None = None,
    ) -> None:
        if acquisition not in ACQUISITIONS:
            raise ValueError(f"acquisition must be one of {ACQUISITIONS}, got {acquisition!r}")
        if not (math.isfinite(exploration_ratio) and exploration_ratio >= 0):
            raise ValueError(f"exploration_ratio must be >= 0, got {exploration_ratio!r}")
        if initial_design < 0:
            raise ValueError(f"initial_design must be >= 0, got {initial_design!r}")
        if not (math.isfinite(ucb_beta) and ucb_beta >= 0):
            raise ValueError(f"ucb_beta must be >= 0, got {ucb_beta!r}")
        if raw_samples < 1 or num_restarts < 0 or fit_subset < 8:
            raise ValueError("raw_samples >= 1, num_restarts >= 0 and fit_subset >= 8 required")
        self.space = space
        self.acquisition = acquisition
        self.exploration_ratio = float(exploration_ratio)
        self.initial_design = int(initial_design)
        self.seed = int(seed)
        self.maximize = bool(maximize)
        self.ucb_beta = float(ucb_beta)
        self.raw_samples = int(raw_samples)
        self.num_restarts = int(num_restarts)
        self.fit_subset = int(fit_subset)
        self.rig_input = bool(rig_input)
        self.prior = prior  # never with rig_input (the campaign file's checks refuse it)
        # The model phase's acquisition (None for random and grid, which need no model).
        self.model_acquisition: ModelAcquisition | None = (
            None if acquisition in PLAN_ACQUISITIONS else load(acquisition)(self.ucb_beta)
        )
        self.grid: tuple[Setting, ...] | None = None
        if acquisition == "grid":
            from orchestrator.optimiser.design import grid_design

            plan = tuple(grid) if grid is not None else tuple(grid_design(space))
            for i, s in enumerate(plan):
                if not space.is_feasible(s):
                    raise ValueError(
                        f"grid[{i}] = {s.frequency_hz} Hz, {s.amplitude_deg} deg is outside the "
                        f"search space or its limits (max speed {space.max_speed_deg_s} deg/s)"
                    )
            if not plan:
                raise ValueError("grid: no feasible setting to sweep")
            self.grid = plan
        elif grid is not None:
            raise ValueError("grid is only used with acquisition='grid'")

    # ------------------------------------------------------------------ public
    def propose(
        self,
        history: Sequence[Observation],
        warm_start: dict[str, Any] | None = None,
        pending: Sequence[Setting] = (),
        *,
        pending_rigs: Sequence[str | None] | None = None,
        rig: str | None = None,
    ) -> Proposal:
        """The next setting; raises :class:`SearchExhausted` when a grid is used up.

        ``pending``: settings other workers are running now (orchestrator/optimiser/pending.py
        says how they enter); none for a single rig. ``pending_rigs`` (one per pending
        setting; None for a rig not recorded) and ``rig`` (the worker name the proposal is
        for; required) are read only when the model takes the rig as an input
        (``rig_input``, campaign ``rigs.differ``); otherwise they are ignored.
        """
        t0 = time.perf_counter()
        _check_inputs(history, warm_start)
        rigs = self._rigs(history, pending, pending_rigs, rig)  # checked in every phase
        abandoned = [o.setting for o in history if o.status == TrialStatus.ABANDONED]
        closed = (TrialStatus.COMPLETED, TrialStatus.ABANDONED)
        done = [o.setting for o in history if o.status in closed]
        done += list(pending)  # running elsewhere: not proposed again while there is more
        completed = [o for o in history if o.status == TrialStatus.COMPLETED]
        # Seeds follow the completed trials only: a failed or interrupted trial leaves the
        # proposal unchanged (the setting is retried), as if it had never been attempted.
        n = len(completed)
        base: _ProposalBase = {
            "acquisition": self.acquisition,
            "n_observations": n,
            "seed": self.seed,
        }

        if self.acquisition == "grid":
            assert self.grid is not None
            for s in self.grid:
                if not any(same_setting(self.space, s, d) for d in done) and (
                    self.space.is_feasible(s, abandoned)
                ):
                    return Proposal(
                        setting=s, phase="grid", generation_seconds=time.perf_counter() - t0, **base
                    )
            raise SearchExhausted(f"grid exhausted: all {len(self.grid)} settings were tried")

        if self.acquisition == "random":
            x = self._random(derive_seed(self.seed, n, 1), abandoned)
            for k in range(1, 100 if pending else 1):  # another draw while x is running already
                if not any(same_setting(self.space, x, p) for p in pending):
                    break
                x = self._random(derive_seed(self.seed, n, 1 + 1000 * k), abandoned)
            return Proposal(
                setting=x, phase="random", generation_seconds=time.perf_counter() - t0, **base
            )

        # The initial design is the first ``initial_design`` trials *started*: a setting
        # running on another rig is one of them (its result is coming), so a parallel
        # campaign lays out no more design points than a sequential one (without this, 3
        # workers took 16.1 trials on average to come within 2 % of the twin's best, with
        # it 14.75: benchmarks/bench_multi_rig.py, 40 seeds). The model needs two completed
        # trials whatever the design's size. With nothing pending the rule is the old one.
        if len(completed) < 2 or len(completed) + len(pending) < self.initial_design:
            for s in design_candidates(self.space, self.seed, abandoned):
                if not any(same_setting(self.space, s, d) for d in done):
                    return Proposal(
                        setting=s,
                        phase="initial",
                        generation_seconds=time.perf_counter() - t0,
                        hyperparameters=dict(warm_start or {}),
                        **base,
                    )
            raise SearchExhausted("every feasible setting of the space was tried")

        with _deterministic(derive_seed(self.seed, n, 2)):
            return self._model_proposal(
                completed, abandoned, warm_start, n, t0, base, pending, rigs
            )

    # ------------------------------------------------------------------ internals
    def _rigs(
        self,
        history: Sequence[Observation],
        pending: Sequence[Setting],
        pending_rigs: Sequence[str | None] | None,
        rig: str | None,
    ) -> RigCodes | None:
        """The rigs' codes with the rig model (bad rig arguments refused), else None."""
        if not self.rig_input:
            return None
        from orchestrator.optimiser.rigs_model import rig_codes

        return rig_codes(history, pending, pending_rigs, rig)

    def _random(self, seed: int, abandoned: Sequence[Setting]) -> Setting:
        if self.space.is_discrete:
            cells = enumerate_feasible(self.space, abandoned)
            if len(cells) == 0:
                raise SearchExhausted("no feasible setting is left")
            idx = int(np.random.default_rng(seed).integers(len(cells)))
            return Setting(float(cells[idx][0]), float(cells[idx][1]))
        rng = np.random.default_rng(seed)
        for i in range(1000):
            # Uniform over the feasible set by rejection; the warped map as a last resort.
            mapping = from_unit if i < 100 else from_box
            x = mapping(self.space, rng.random((64, 2)))
            ok = self.space.feasible(x, abandoned)
            if np.any(ok):
                return self._finalise(x[np.argmax(ok)])
        raise SearchExhausted("no feasible setting found outside the abandoned ones")

    def _finalise(self, x: NDArray[np.float64]) -> Setting:
        """Snap to bounds and set values, and make ``4 A f <= v`` hold as the rig checks it."""
        (f_lo, a_lo), (f_hi, a_hi) = self.space.bounds
        f = float(np.clip(x[0], f_lo, f_hi))
        a = float(np.clip(x[1], a_lo, a_hi))
        for dim, val, i in ((self.space.frequency_hz, f, 0), (self.space.amplitude_deg, a, 1)):
            if isinstance(dim, Choice):
                vals = np.asarray(dim.values)
                snapped = float(vals[np.argmin(np.abs(vals - val))])
                f, a = (snapped, a) if i == 0 else (f, snapped)
        if not self.space.is_discrete:
            # A point from the search can be a rounding error over the limit: pull it inside
            # as the rig's guard computes the speed (float32 on the wire).
            f, a = self.space.onto_speed_limit(f, a)
        return Setting(f, a)

    def _xy(self, obs: Sequence[Observation]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        x = np.array([[o.frequency_hz, o.amplitude_deg] for o in obs], dtype=np.float64)
        y = np.array([o.value for o in obs], dtype=np.float64)
        return self.space.to_unit(x), (y if self.maximize else -y)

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
        from orchestrator.optimiser import pending as believer

        chosen = self.model_acquisition
        assert chosen is not None  # random and grid returned before the model phase
        warm = warm_start or {}
        observed, model, fit_s, hp = self._objective(completed, warm, pending, rigs)
        code = None if rigs is None else rigs.rig_code  # the model seen at the target rig
        posterior: Any = CachedPosterior
        if self.prior is not None:  # the multi-task GP is seen at the rig's task
            code, posterior = self.prior.posterior(hp, code)
        duration_model = None
        if chosen.fits_duration:
            timed = [(o, o.duration_s) for o in completed if o.duration_s is not None]
            if len(timed) >= 2:
                xt = self.space.to_unit([[o.frequency_hz, o.amplitude_deg] for o, _ in timed])
                yt = np.log([duration_s for _, duration_s in timed])
                duration_model, fit_t = gp.fit(xt, yt, warm.get("duration"), self.fit_subset)
                fit_s += fit_t
                hp["duration"] = gp.hyperparameters(duration_model)

        raw_seed = derive_seed(self.seed, n, 3)
        # The search evaluates the posterior hundreds of times: do the training solves once.
        fitted = posterior(model, rig_code=code)
        duration = CachedPosterior(duration_model) if duration_model is not None else None
        acqf = chosen.build(fitted, duration)
        acqf = believer.excluding(acqf, self.space, pending, observed, code, posterior)
        x, value = self._maximise(acqf, abandoned, raw_seed)
        retries = 0
        first_posterior = self._posterior(fitted, x)
        if chosen.overexploit_rule:
            # Expected-improvement-plus (bayesopt): a point whose posterior std is below
            # exploration_ratio * noise std is over-exploiting; scale the kernel's signal
            # variance by the iteration count, then by further factors of 10, and maximise
            # again, at most five times.
            sigma_noise = gp.noise_std(model)
            std = first_posterior[1]
            while retries < MAX_OVEREXPLOIT_RETRIES and std < self.exploration_ratio * sigma_noise:
                factor = len(completed) * 10.0**retries
                retries += 1
                # The same fit with its signal variance scaled (noise, mean, data unchanged).
                current = posterior(model, signal_variance_factor=factor, rig_code=code)
                acqf = chosen.build(current, duration)
                acqf = believer.excluding(acqf, self.space, pending, observed, code, posterior)
                x, value = self._maximise(acqf, abandoned, raw_seed)
                std = self._posterior(current, x)[1]
            hp["overexploit_factor"] = len(completed) * 10.0 ** (retries - 1) if retries else 1.0
        mean, std = self._posterior(fitted, x) if retries else first_posterior
        setting = self._finalise(x)
        return Proposal(
            setting=setting,
            phase="model",
            acquisition_value=chosen.reported_value(value),
            posterior_mean=mean if self.maximize else -mean,
            posterior_std=std,
            overexploit_retries=retries,
            fit_seconds=fit_s,
            generation_seconds=time.perf_counter() - t0 - fit_s,
            hyperparameters=hp,
            **base,
        )

    def _objective(
        self,
        completed: Sequence[Observation],
        warm: dict[str, Any],
        pending: Sequence[Setting],
        rigs: RigCodes | None,
    ) -> tuple[SingleTaskGP, SingleTaskGP, float, dict[str, Any]]:
        """The objective GP on the completed trials, it believing the pending ones, the fit's
        seconds and the hyperparameters to store (with the rig model, the rigs' codes)."""
        from orchestrator.optimiser import pending as believer

        x_unit, y = self._xy(completed)
        x_pending = believer.unit(self.space, pending)
        if self.prior is not None:  # the twin's landscape as a second task, or the plain GP
            return self.prior.fit(x_unit, y, x_pending, warm, self.fit_subset, self.maximize)
        build: Callable[[NDArray[np.float64], NDArray[np.float64]], SingleTaskGP] = gp.build_gp
        if rigs is not None:
            from orchestrator.optimiser.rigs_model import build_rig_gp

            x_unit = rigs.inputs(x_unit, [o.rig for o in completed])
            x_pending = rigs.inputs(x_pending, rigs.pending)  # each believed at its own rig
            build = build_rig_gp
        model, fit_s = gp.fit(x_unit, y, warm.get("objective"), self.fit_subset, build)
        hp: dict[str, Any] = {"objective": gp.hyperparameters(model)}
        if rigs is not None:
            hp["rigs"] = rigs.to_json()
        return model, believer.believe(model, x_pending), fit_s, hp

    def _posterior(self, model: CachedPosterior, x: NDArray[np.float64]) -> tuple[float, float]:
        xu = torch.as_tensor(self.space.to_unit(x), dtype=gp.DTYPE).reshape(1, 2)
        with torch.no_grad():
            mean, var = model.mean_and_variance(xu)
        return float(mean.reshape(())), float(var.sqrt().reshape(()))

    # Candidates per acquisition call: an analytic acquisition is cheapest in big batches.
    evaluate_chunk = 2048

    def _evaluate(self, acqf: Any, x: NDArray[np.float64]) -> NDArray[np.float64]:
        xu = torch.as_tensor(self.space.to_unit(x), dtype=gp.DTYPE).unsqueeze(-2)
        out = []
        with torch.no_grad():
            for chunk in torch.split(xu, self.evaluate_chunk):
                out.append(acqf(chunk))
        return torch.cat(out).numpy()

    def _maximise(
        self, acqf: Any, abandoned: Sequence[Setting], seed: int
    ) -> tuple[NDArray[np.float64], float]:
        """Best feasible point and its acquisition value (on a :class:`CachedPosterior`)."""
        x = self._search(acqf, abandoned, seed)
        return x, float(self._evaluate(acqf, x[None, :])[0])

    def _search(self, acqf: Any, abandoned: Sequence[Setting], seed: int) -> NDArray[np.float64]:
        """Seeded raw candidates, then L-BFGS-B (over the feasible box map) from the best few."""
        from botorch.generation.gen import gen_candidates_scipy

        space = self.space
        if space.is_discrete:
            cells = enumerate_feasible(space, abandoned)
            if len(cells) == 0:
                raise SearchExhausted("no feasible setting is left")
            vals = self._evaluate(acqf, cells)
            i = int(np.argmax(vals))
            return cells[i]
        raw = from_box(space, sobol_points(seed, self.raw_samples))
        ok = space.feasible(raw, abandoned)
        # A set-valued axis is indexed by its z coordinate, so each value gets ~raw/k points.
        if not np.any(ok):
            raise SearchExhausted("no feasible candidate outside the abandoned settings")
        raw = raw[ok]
        vals = self._evaluate(acqf, raw)
        order = np.argsort(-vals, kind="stable")
        best_x, best_v = raw[order[0]], float(vals[order[0]])
        starts = raw[order[: self.num_restarts]]
        if len(starts) == 0:
            return best_x
        x0 = torch.as_tensor(starts, dtype=gp.DTYPE).unsqueeze(-2)  # (b, 1, 2)
        box = acq.BoxMap(
            space,
            x0[..., 0] if isinstance(space.frequency_hz, Choice) else None,
            x0[..., 1] if isinstance(space.amplitude_deg, Choice) else None,
        )
        try:
            # L-BFGS-B stopping on a flat or log-scale ridge is harmless (we keep the best
            # point seen); BoTorch forces such warnings to "always", so record and drop them.
            with warnings.catch_warnings(record=True):
                z, _ = gen_candidates_scipy(
                    box.to_z(x0), acq.OnBox(acqf, box), 0.0, 1.0, options={"maxiter": 20}
                )
        except RuntimeError:
            return best_x  # a failed local search keeps the raw candidate
        with torch.no_grad():
            refined = box.to_setting(z).reshape(-1, 2).numpy()
        for row in refined:
            s = self._finalise(row)
            x = np.array([s.frequency_hz, s.amplitude_deg], dtype=np.float64)
            if not space.feasible(x, abandoned):
                continue
            v = float(self._evaluate(acqf, x[None, :])[0])
            if v > best_v:
                best_x, best_v = x, v
        return best_x


__all__ = [
    "MAX_OVEREXPLOIT_RETRIES",
    "STATUSES",
    "Observation",
    "Phase",
    "Proposal",
    "Proposer",
    "SearchExhausted",
    "Status",
    "derive_seed",
]


def _check_inputs(history: Sequence[Observation], warm_start: object) -> None:
    """Refuse a history or warm start of the wrong kind with a message that names it."""
    if warm_start is not None and not isinstance(warm_start, dict):
        raise ValueError(
            f"warm_start must be a dict (a previous Proposal.hyperparameters) or None, "
            f"got {type(warm_start).__name__}"
        )
    for i, obs in enumerate(history):
        if not isinstance(obs, Observation):
            raise ValueError(f"history[{i}] must be an Observation, got {type(obs).__name__}")
