"""Do the rigs agree? Paired measurements of one setting on two rigs, and their statistics.

``tentacle results rigs`` (orchestrator/commands/results_rigs.py) prints this document. For
each pair of rigs (workers) the settings both measured (``optimiser.design.same_setting``;
a rig's several measurements of one setting are averaged) give paired differences
``d = value(second rig) - value(first rig)``, names in sorted order. Per metric: the mean of
``d``, its 95 % confidence interval ``mean +- t(0.975, n - 1) * sd / sqrt(n)`` (Student's t,
sd with n - 1) and a verdict against a tolerance:

- ``agree``: the interval contains 0 and lies inside +- the tolerance (an equivalence
  test: the data rule out any difference that matters);
- ``differ``: the interval excludes 0 and reaches beyond the tolerance;
- ``offset within tolerance``: the interval excludes 0 but lies inside +- the tolerance (a
  real offset too small to matter; with noise alone 1 pair of rigs in 20 shows one);
- ``inconclusive``: the interval contains 0 but reaches beyond the tolerance (too few or
  too noisy pairs to tell: a mean near 0 with a wide interval is not an agreement);
- ``too few pairs``: fewer than 2 (``rigs.cross_check_every`` makes them).

Tolerances: TWI 0.05 (five times the 0.01 trial-to-trial sd the optimiser benchmarks assume,
docs/optimiser.md), tip deflection 2 deg, thrust 10 % of the pair's mean. The thrust is
compared as a *relative* difference ``d / mean(|a|, |b|)``: a load cell's gain error scales
every thrust by one factor, so relative differences are the same at every setting.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import combinations
from typing import TYPE_CHECKING, Any

from orchestrator.metric_registry import AMPLITUDE, THRUST, TIP_DEFLECTION, TWI, Metric
from orchestrator.trial_state import TrialStatus

if TYPE_CHECKING:
    from orchestrator.optimiser import SearchSpace
    from orchestrator.store.records import TrialRecord
    from orchestrator.store.rig_reads import LeaseRecord


@dataclass(frozen=True)
class Compared:
    """A metric as the report compares it."""

    metric: Metric
    tolerance: float  # SI, or a fraction for a relative comparison
    relative: bool = False


COMPARED: tuple[Compared, ...] = (
    Compared(TWI, 0.05),
    Compared(TIP_DEFLECTION, math.radians(2.0)),
    Compared(THRUST, 0.10, relative=True),
)
HINT = (
    "fewer than 2 settings measured on both rigs: set rigs.cross_check_every in the "
    "campaign file (every N-th new slot of a worker re-measures another rig's best setting)"
)
# Cross-checks are on but too few have been made yet: only more trials help.
HINT_WAIT = (
    "fewer than 2 settings measured on both rigs yet: with rigs.cross_check_every: {every}, "
    "every {every}-th new slot of a worker re-measures another rig's best setting, so more "
    "trials bring the pairs"
)


def hint(few_pairs: bool, cross_check_every: int) -> str | None:
    """What to do about too few pairs; asks to set cross_check_every only when it is not."""
    if not few_pairs:
        return None
    return HINT if cross_check_every <= 0 else HINT_WAIT.format(every=cross_check_every)


def t_quantile(p: float, dof: int) -> float:
    """Student's t quantile (scipy.stats.t.ppf)."""
    from scipy.stats import t

    return float(t.ppf(p, dof))


def verdict(low: float, high: float, tolerance: float) -> str:
    """The module docstring's verdict of one interval."""
    inside = -tolerance < low and high < tolerance
    if low <= 0.0 <= high:
        return "agree" if inside else "inconclusive"
    return "offset within tolerance" if inside else "differ"


def paired_stats(differences: Sequence[float], tolerance: float) -> dict[str, Any]:
    """n, mean, sd, the 95 % interval of the mean and the verdict of paired differences."""
    n = len(differences)
    out: dict[str, Any] = {"n_pairs": n, "mean": None, "sd": None, "ci95": None}
    out["tolerance"] = tolerance
    if n == 0:
        return out | {"verdict": "too few pairs"}
    mean = math.fsum(differences) / n
    out["mean"] = mean
    if n < 2:
        return out | {"verdict": "too few pairs"}
    sd = math.sqrt(math.fsum((d - mean) ** 2 for d in differences) / (n - 1))
    half = t_quantile(0.975, n - 1) * sd / math.sqrt(n)
    low, high = mean - half, mean + half
    return out | {"sd": sd, "ci95": [low, high], "verdict": verdict(low, high, tolerance)}


def _value(t: TrialRecord, m: Metric) -> float | None:
    value = getattr(t, m.column)
    return None if value is None or not math.isfinite(value) else float(value)


def _mean(values: Sequence[float | None]) -> float | None:
    got = [v for v in values if v is not None]
    return math.fsum(got) / len(got) if got else None


def settings_by_rig(space: SearchSpace, trials: Sequence[TrialRecord]) -> list[dict[str, Any]]:
    """Completed trials of named workers grouped by setting: each setting's trials per rig."""
    from orchestrator.optimiser import Setting
    from orchestrator.optimiser.design import same_setting

    groups: list[tuple[Setting, dict[str, list[TrialRecord]]]] = []
    for t in trials:
        if t.status != TrialStatus.COMPLETED or t.worker is None:
            continue
        here = Setting(t.frequency_hz, t.amplitude_deg)
        for setting, by_rig in groups:
            if same_setting(space, setting, here):
                by_rig.setdefault(t.worker, []).append(t)
                break
        else:
            groups.append((here, {t.worker: [t]}))
    out = []
    for setting, by_rig in groups:
        rigs = {
            worker: {
                "trial_ids": [t.id for t in got],
                **{c.metric.json_name: _mean([_value(t, c.metric) for t in got]) for c in COMPARED},
            }
            for worker, got in sorted(by_rig.items())
        }
        out.append(
            {
                "frequency_hz": setting.frequency_hz,
                "amplitude_rad": AMPLITUDE.si(setting.amplitude_deg),
                "rigs": rigs,
            }
        )
    return out


def _difference(c: Compared, a: float, b: float) -> float | None:
    if not c.relative:
        return b - a
    scale = (abs(a) + abs(b)) / 2.0
    return (b - a) / scale if scale > 0 else None


def pair_summary(first: str, second: str, settings: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Paired differences (second - first) at the settings both rigs measured, per metric."""
    both = [s for s in settings if first in s["rigs"] and second in s["rigs"]]
    metrics: dict[str, Any] = {}
    for c in COMPARED:
        name = c.metric.json_name
        pairs = [(s["rigs"][first][name], s["rigs"][second][name]) for s in both]
        pairs = [(a, b) for a, b in pairs if a is not None and b is not None]
        diffs = [d for a, b in pairs if (d := _difference(c, a, b)) is not None]
        stats = paired_stats(diffs, c.tolerance)
        mean_a = _mean([a for a, _ in pairs])
        mean_b = _mean([b for _, b in pairs])
        ratio = mean_b / mean_a if mean_a and mean_b is not None else None
        metrics[name] = {
            "statistic": "relative_difference" if c.relative else "difference",
            "differences": diffs,
            **stats,
            "ratio_of_means": ratio,
        }
    return {"rigs": [first, second], "difference": f"{second} - {first}", "metrics": metrics}


def calibration_text(calibration: dict[str, Any] | None) -> str:
    """The calibration's overrides as ``load.counts_per_newton=85520``; ``defaults`` if none."""
    if calibration is None:
        return "-"
    parts = [
        f"{block}.{key}={value:g}" if isinstance(value, float) else f"{block}.{key}={value}"
        for block, fields in sorted(calibration.items())
        if isinstance(fields, dict)
        for key, value in sorted(fields.items())
        if value is not None
    ]
    return ", ".join(parts) if parts else "defaults"


def calibration_hash(calibration: dict[str, Any] | None) -> str | None:
    if calibration is None:
        return None
    text = json.dumps(calibration, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def rig_rows(
    trials: Sequence[TrialRecord], leases: Sequence[LeaseRecord], maximize: bool
) -> list[dict[str, Any]]:
    """Per worker: its rig as its latest trial lease records it, trials completed, best TWI."""
    by_worker: dict[str, list[LeaseRecord]] = {}
    for lease in leases:
        by_worker.setdefault(lease.worker, []).append(lease)
    out = []
    for worker, own in sorted(by_worker.items()):
        last = own[-1]
        kinds = {
            (x.rig, x.rig_identity, calibration_hash(x.calibration), x.estimator_hash) for x in own
        }
        done = [t for t in trials if t.worker == worker and t.status == TrialStatus.COMPLETED]
        twis = [v for t in done if (v := _value(t, TWI)) is not None]
        out.append(
            {
                "worker": worker,
                "port": last.rig,
                "rig_identity": last.rig_identity,
                "calibration": last.calibration,
                "calibration_hash": calibration_hash(last.calibration),
                "estimator_hash": last.estimator_hash,
                "configurations": len(kinds),  # > 1: the rig changed during the campaign
                "trials_completed": len(done),
                "best_twi": (max(twis) if maximize else min(twis)) if twis else None,
            }
        )
    return out


def agreement(
    space: SearchSpace,
    trials: Sequence[TrialRecord],
    leases: Sequence[LeaseRecord],
    *,
    twi_maximize: bool = True,
    cross_check_every: int = 0,
) -> dict[str, Any]:
    """The whole report: the rigs, the settings measured on several, the pairs' summaries;
    ``cross_check_every`` is the campaign file's (its hint depends on it)."""
    rigs = rig_rows(trials, leases, twi_maximize)
    settings = settings_by_rig(space, trials)
    shared = [s for s in settings if len(s["rigs"]) >= 2]
    names = [r["worker"] for r in rigs]
    pairs = [pair_summary(a, b, shared) for a, b in combinations(names, 2)]
    few = any(p["metrics"][TWI.json_name]["n_pairs"] < 2 for p in pairs)
    return {
        "rigs": rigs,
        "settings": shared,
        "pairs": pairs,
        "tolerances": {
            c.metric.json_name: {"value": c.tolerance, "relative": c.relative} for c in COMPARED
        },
        "hint": hint(few or not pairs, cross_check_every),
    }
