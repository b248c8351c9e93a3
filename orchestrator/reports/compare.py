"""Comparing campaigns: best so far, simple regret on the twin, trials to within 2 %.

This is how a lab compares acquisition functions, tentacles or materials: the campaigns
(from one database or several) must optimise the same metric in the same direction.

- Best so far: after each trial (x: trials run, the slot index + 1), the best measured
  objective of the completed trials up to it.
- Simple regret (campaigns on the twin only): ``|f* - f_true(x_n)|`` signed so that 0 is
  the optimum, where ``x_n`` is the best-so-far trial's setting, ``f_true`` the twin's
  noise-free objective stored with it, and ``f*`` the twin's true optimum over the
  campaign's search space (``twin_optimum``: the grid of the space's values, or 15 points
  along a continuous axis, refined by a bounded scalar search on the best amplitude).
  It can rise: a noisy measurement may make a truly worse trial the best measured one.
- Simple regret of the true best (``true_best_regret``): ``f*`` minus the best true value
  of the trials so far; it never rises, and is what the figure draws solid.
- Trials to within 2 %: the first "trials run" at which the best so far is within 2 % of
  the reference (``|reference - value| <= 0.02 |reference|``). The reference is the twin's
  optimum, compared with the true objective of the best-so-far trial (its regret), when
  every campaign ran on the twin; otherwise the best measured objective of all the compared
  campaigns, compared with each one's measured best so far.

Values are SI (the objective's unit); the CLI and figure show them in display units.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from orchestrator.errors import UserInputError
from orchestrator.trial_state import TrialStatus

TOLERANCE = 0.02
GRID_POINTS = 15
REFINE_STEPS = 12  # the bounded search's most steps


@dataclass
class Compared:
    """One campaign of a comparison, as read from its database."""

    label: str
    database: str
    record: Any
    trials: list[Any]
    config: Any
    optimum: dict[str, float] | None = None
    series: dict[str, list[Any]] = field(default_factory=dict)
    # The twin's prediction of each completed trial (reports/twin_prediction.py), by index,
    # and which twin it is (a preset name or file).
    predictions: dict[int, float] | None = None
    twin: str | None = None


def parse_spec(spec: str, default_db: str) -> tuple[str, str]:
    """``NAME`` (in ``default_db``) or ``DB:NAME`` (the last colon splits) -> (db, name)."""
    db, sep, name = spec.rpartition(":")
    if not sep:
        return default_db, spec
    if not name:
        raise UserInputError(f"{spec!r}: no campaign name after the colon (DB:NAME)")
    if not db:
        raise UserInputError(f"{spec!r}: no database before the colon (DB:NAME)")
    if db.endswith(("sqlite", "postgresql", "postgres")) or name.startswith("//"):
        return default_db, spec  # a URL scheme's colon, not DB:NAME
    return db, name


def objective_of(runs: Sequence[Compared]) -> tuple[str, str]:
    """The one (metric, direction) the campaigns share; UserInputError when they differ."""
    pairs = {(r.config.objective.metric, r.config.objective.direction) for r in runs}
    if len(pairs) != 1:
        listing = "; ".join(
            f"{r.label}: {r.config.objective.direction} {r.config.objective.metric}" for r in runs
        )
        raise UserInputError(f"the campaigns optimise different objectives ({listing})")
    ((metric, direction),) = pairs
    return metric, direction


def best_so_far(trials: Sequence[Any], direction: str) -> dict[str, list[Any]]:
    """Per completed trial in slot order: trials run, objective, best so far, its trial."""
    sign = 1.0 if direction == "maximize" else -1.0
    out: dict[str, list[Any]] = {"trials_run": [], "index": [], "objective": [], "best": []}
    out["best_index"] = []
    best: Any = None
    for t in sorted(trials, key=lambda t: (t.index, t.attempt)):
        if (
            t.status != TrialStatus.COMPLETED
            or t.objective is None
            or not math.isfinite(t.objective)
        ):
            continue
        if best is None or sign * t.objective > sign * best.objective:
            best = t  # ties keep the earlier trial, as `results best` does
        out["trials_run"].append(t.index + 1)
        out["index"].append(t.index)
        out["objective"].append(t.objective)
        out["best"].append(best.objective)
        out["best_index"].append(best.index)
    return out


def true_objective(trial: Any, metric: str) -> float | None:
    """The twin's noise-free objective stored with a trial (None on hardware)."""
    from orchestrator.metric_registry import metric as registry_metric

    value = getattr(trial, f"truth_{registry_metric(metric).column}", None)
    return None if value is None else float(value)


def regrets(run: Compared, metric: str, direction: str) -> list[float | None] | None:
    """Simple regret after each trial of ``run.series`` (None without the twin's optimum)."""
    if run.optimum is None:
        return None
    sign = 1.0 if direction == "maximize" else -1.0
    by_index = {t.index: t for t in run.trials if t.status == TrialStatus.COMPLETED}
    out: list[float | None] = []
    for i in run.series["best_index"]:
        truth = true_objective(by_index[i], metric)
        out.append(None if truth is None else sign * (run.optimum["objective"] - truth))
    return out


def true_best_regrets(run: Compared, metric: str, direction: str) -> list[float | None] | None:
    """The simple regret of the best trial so far by its true value, after each trial of
    ``run.series``: never rises (``regrets`` follows the best *measured* trial, whose true
    value can be worse than an earlier trial's). None without the twin's optimum."""
    if run.optimum is None:
        return None
    sign = 1.0 if direction == "maximize" else -1.0
    by_index = {t.index: t for t in run.trials if t.status == TrialStatus.COMPLETED}
    out: list[float | None] = []
    best: float | None = None
    for i in run.series["index"]:
        truth = true_objective(by_index[i], metric)
        if truth is not None:
            gap = sign * (run.optimum["objective"] - truth)
            best = gap if best is None else min(best, gap)
        out.append(best)
    return out


def trials_to_within(
    trials_run: Sequence[int],
    values: Sequence[float | None],
    reference: float,
    direction: str,
    tolerance: float = TOLERANCE,
    *,
    gaps: bool = False,
) -> int | None:
    """The first ``trials_run`` whose value is within ``tolerance`` of ``reference``
    (``gaps``: the values are already regrets, ``reference - value`` signed)."""
    sign = 1.0 if direction == "maximize" else -1.0
    bound = tolerance * abs(reference)
    for n, v in zip(trials_run, values, strict=True):
        if v is None:
            continue
        gap = v if gaps else sign * (reference - v)
        if gap <= bound:
            return int(n)
    return None


def twin_preset(config: Any) -> str | None:
    """The twin preset behind a campaign's rig port, or None for hardware (and for the
    robot: the tank twin's optimum is not the robot's)."""
    if getattr(config, "robot", None) is not None:
        return None
    port = str(config.rig.port)
    try:
        if port.startswith("sim://"):
            from drivers.sim.protocol_sim import parse_sim_url

            return parse_sim_url(port)[0]
        if port.startswith("simavr://"):
            from drivers.sim.protocol_simavr import parse_simavr_url

            return parse_simavr_url(port)[0]
    except ValueError:
        return None
    return None


def _axis(axis: Any, to_hz: Any) -> tuple[list[float], tuple[float, float] | None]:
    """(grid, continuous bounds or None) of a search-space axis, in Hz or deg."""
    if axis.values is not None:
        return sorted(to_hz(float(v)) for v in axis.values), None
    lo, hi = to_hz(float(axis.min)), to_hz(float(axis.max))
    step = (hi - lo) / (GRID_POINTS - 1)
    return [lo + i * step for i in range(GRID_POINTS)], (lo, hi)


def optimum_key(config: Any) -> str | None:
    """What a campaign's twin optimum depends on, as one key (None: not on the twin).

    The preset, not the rig URL: the optimum is the twin's noise-free truth, the same for
    every ``seed=`` (``Twin.true_metrics`` draws no random numbers), so two seeds of a
    preset share one optimum.
    """
    preset = twin_preset(config)
    if preset is None:
        return None
    cycles = (config.protocol.warmup_cycles, config.protocol.measured_cycles)
    return repr((preset, config.search_space, config.objective, config.twi, cycles))


def optimum_points(config: Any) -> int:
    """At most how many twin simulations ``twin_optimum`` runs (the length of its bar)."""
    f_grid, f_range = _axis(config.search_space.frequency, config.frequency_to_hz)
    a_grid, _ = _axis(config.search_space.amplitude_deg, float)
    return len(f_grid) * len(a_grid) + (REFINE_STEPS + 1 if f_range is not None else 0)


class TwinOptima:
    """The twins' true optima of a comparison, each computed once (``optimum_key``), and
    each (preset, setting) simulated once: the grid's best point is met again by the
    bounded search, and campaigns of one preset share settings."""

    def __init__(self) -> None:
        self._optima: dict[str, dict[str, float] | None] = {}
        self._values: dict[tuple[Any, ...], dict[str, float]] = {}
        self._twins: dict[str, Any] = {}

    def optimum(self, config: Any, progress: Any = None) -> dict[str, float] | None:
        """``twin_optimum(config)``, from the cache when its key was computed before."""
        key = optimum_key(config)
        if key is None:
            return None
        if key not in self._optima:
            self._optima[key] = twin_optimum(config, progress, self)
        return self._optima[key]

    def known(self, config: Any) -> bool:
        """Whether ``optimum(config)`` is already computed (or not on the twin)."""
        key = optimum_key(config)
        return key is None or key in self._optima

    def true_metrics(self, preset: str, f_hz: float, a_deg: float, cycles: tuple[int, int]) -> Any:
        """The twin's noise-free metrics at one setting, simulated once."""
        point = (preset, f_hz, a_deg, cycles)
        if point not in self._values:
            if preset not in self._twins:
                from drivers.sim.twin import Twin

                self._twins[preset] = Twin.from_preset(preset)
            twin = self._twins[preset]
            self._values[point] = twin.true_metrics(
                f_hz, math.radians(a_deg), warmup_cycles=cycles[0], measured_cycles=cycles[1]
            )
        return self._values[point]


def twin_optimum(
    config: Any, progress: Any = None, cache: TwinOptima | None = None
) -> dict[str, float] | None:
    """The twin's true optimum of the campaign's objective over its search space.

    Grid of the axes (values, or 15 points along a range), then, on a continuous frequency
    axis, a bounded scalar search (scipy) between the best grid point's neighbours at its
    amplitude. None when the campaign did not run on the twin. ``progress`` is called once
    a simulation; ``cache`` shares simulated settings between campaigns.
    """
    preset = twin_preset(config)
    if preset is None:
        return None
    from scipy.optimize import minimize_scalar

    from drivers.sim.twin_metrics import twi_key

    sims = cache or TwinOptima()
    metric, sign = (
        config.objective.metric,
        (1.0 if config.objective.direction == "maximize" else -1.0),
    )
    key = {"twi": twi_key(config.twi.field, config.twi.frame, "affine")}.get(metric)
    key = key or {"tip_deflection": "tip_deflection", "thrust": "thrust_mean"}[metric]
    cycles = (config.protocol.warmup_cycles, config.protocol.measured_cycles)

    def value(f_hz: float, a_deg: float) -> float:
        if progress is not None:
            progress()
        return float(sims.true_metrics(preset, float(f_hz), float(a_deg), cycles)[key])

    f_grid, f_range = _axis(config.search_space.frequency, config.frequency_to_hz)
    a_grid, _ = _axis(config.search_space.amplitude_deg, float)
    best = max(
        ((f, a, value(f, a)) for a in a_grid for f in f_grid if not config.is_abandoned(f, a)),
        key=lambda p: sign * p[2],
    )
    f_best, a_best, v_best = best
    if f_range is not None:
        i = f_grid.index(f_best)
        lo, hi = f_grid[max(i - 1, 0)], f_grid[min(i + 1, len(f_grid) - 1)]
        found = minimize_scalar(
            lambda f: -sign * value(f, a_best),
            bounds=(lo, hi),
            method="bounded",
            options={"xatol": 1e-3 * (hi - lo) + 1e-9, "maxiter": REFINE_STEPS},
        )
        refined = -sign * float(found.fun)
        if sign * refined > sign * v_best:
            f_best, v_best = float(found.x), refined
    return {"frequency_hz": f_best, "amplitude_rad": math.radians(a_best), "objective": v_best}


def comparison(
    runs: Sequence[Compared], tolerance: float = TOLERANCE, optimum: float | None = None
) -> dict[str, Any]:
    """The comparison document (``results compare --json``), values SI.

    ``optimum`` (given by the user) replaces the twin's computed optimum of every campaign.
    """
    from orchestrator.metric_registry import metric as registry_metric
    from orchestrator.store.views import UNITS

    metric, direction = objective_of(runs)
    for r in runs:
        r.series = best_so_far(r.trials, direction)
        if optimum is not None:
            r.optimum = {"objective": optimum}
    on_twin = all(r.optimum is not None for r in runs)
    sign = 1.0 if direction == "maximize" else -1.0
    observed = [v for r in runs for v in r.series["objective"]]
    if optimum is not None:
        kind = "the given optimum (--optimum)"
    elif on_twin:
        kind = "the twin's true optimum (each campaign's own)"
    else:
        kind = "the best measured objective of the compared campaigns"
    best_all = max(observed, key=lambda v: sign * v) if observed else None
    campaigns = [_entry(r, metric, direction, tolerance, on_twin, best_all) for r in runs]
    m = registry_metric(metric)
    return {
        "objective": {"metric": metric, "direction": direction, "unit": m.unit or "1"},
        "tolerance": tolerance,
        "reference": kind,
        "units": {
            **UNITS,
            "regret": "the objective's unit",
            "true_best_regret": "the objective's unit",
            "best_so_far": "the objective's unit",
        },
        "campaigns": campaigns,
    }


def _entry(
    r: Compared,
    metric: str,
    direction: str,
    tolerance: float,
    on_twin: bool,
    best_all: float | None,
) -> dict[str, Any]:
    """One campaign's part of the comparison document."""
    from orchestrator.store.views import trial_json

    regret = regrets(r, metric, direction)
    true_best = true_best_regrets(r, metric, direction)
    run = r.series["trials_run"]
    reference: float | None
    if on_twin and r.optimum is not None and regret is not None:
        reference = r.optimum["objective"]
        n_within = trials_to_within(run, regret, reference, direction, tolerance, gaps=True)
    else:
        reference = best_all
        n_within = None
        if reference is not None:
            n_within = trials_to_within(run, r.series["best"], reference, direction, tolerance)
    by_index = {t.index: t for t in r.trials if t.status == TrialStatus.COMPLETED}
    best_index = r.series["best_index"][-1] if r.series["best_index"] else None
    rows = zip(
        run,
        r.series["index"],
        r.series["objective"],
        r.series["best"],
        r.series["best_index"],
        strict=True,
    )
    return {
        "label": r.label,
        "database": r.database,
        "name": r.record.name,
        "acquisition": r.config.optimiser.acquisition,
        "f0_hz": r.config.f0_hz,
        "completed_trials": len(run),
        "best": None if best_index is None else trial_json(by_index[best_index]),
        "reference": reference,
        "trials_to_within": n_within,
        "optimum": r.optimum,
        **_twin_summary(r),
        "trials": [
            {
                "trials_run": n,
                "index": i,
                "objective": v,
                "best_so_far": b,
                "best_index": bi,
                "regret": None if regret is None else regret[k],
                "true_best_regret": None if true_best is None else true_best[k],
                **_twin_of(r, i, v),
            }
            for k, (n, i, v, b, bi) in enumerate(rows)
        ],
    }


def _twin_of(r: Compared, index: int, measured: float) -> dict[str, float | None]:
    """A trial's twin prediction and the measurement minus it (None: no twin)."""
    twin = None if r.predictions is None else r.predictions.get(index)
    return {"twin": twin, "twin_difference": None if twin is None else measured - twin}


def _twin_summary(r: Compared) -> dict[str, Any]:
    """Which twin predicted the trials and the mean of measured minus predicted."""
    diffs = [
        v - r.predictions[i]
        for i, v in zip(r.series["index"], r.series["objective"], strict=True)
        if r.predictions is not None and i in r.predictions
    ]
    return {
        "twin": r.twin if r.predictions is not None else None,
        "twin_mean_difference": sum(diffs) / len(diffs) if diffs else None,
    }
