"""The JSON documents the dashboard serves and draws from.

The three API documents are the CLI's ``--json`` documents, built from the same views
(``orchestrator.store.views``): ``/api/campaigns`` is ``results list --json``,
``/api/campaigns/NAME/trials`` is ``results show NAME --json`` and
``/api/campaigns/NAME/trials/INDEX`` is ``results trial NAME INDEX --json`` (a test compares
them with the CLI's output). Values are SI with a ``units`` map. The campaign list adds one
key per campaign, ``progress``, with what the dashboard shows beyond the CLI.

What the pages show follows the unit rule (docs/interfaces.md, "Units"): the objective in
its display unit (degrees for the tip deflection), labelled with it
(``orchestrator.metric_registry``). The CLI's documents stay SI; the display values are
added beside them (``progress.best.display``) or live in the plot documents
(``objective_display``, ``best_so_far``), which are display-ready.
"""

from __future__ import annotations

import datetime as dt
import functools
import math
from collections.abc import Sequence
from typing import Any

from orchestrator.config.outcomes import is_feasible
from orchestrator.errors import UserInputError
from orchestrator.metric_registry import metric
from orchestrator.store.store import FAULT_FIELDS, CampaignRecord, Store, TrialRecord
from orchestrator.store.views import (
    UNITS,
    best_trial,
    campaign_json,
    finished_slots,
    iso,
    rescore_json,
    trial_detail_json,
    trial_json,
)
from orchestrator.trial_state import CampaignStatus, TrialStatus

# Link faults counted in the campaign list (frames_expected/received are not faults).
_FAULT_COUNTERS = tuple(f for f in FAULT_FIELDS if f not in ("frames_expected", "frames_received"))


def stored_config(record: CampaignRecord) -> Any:
    """The campaign's validated config from its stored YAML, or None if it no longer parses."""
    return _parsed(record.yaml_text, record.name)


@functools.lru_cache(maxsize=64)
def _parsed(yaml_text: str, name: str) -> Any:
    # Validating a campaign file takes a while; the stored text rarely changes (--extend).
    from orchestrator.config import config_from_stored

    try:
        return config_from_stored(yaml_text, f"campaign {name!r} (stored)")
    except UserInputError:
        return None


def objective_of(config: Any) -> dict[str, str]:
    if config is None:
        return {"metric": "objective", "direction": "maximize"}
    return {"metric": config.objective.metric, "direction": config.objective.direction}


def objective_display(config: Any) -> dict[str, Any]:
    """The objective as the pages show it: ``label`` with the display unit (an axis title,
    a column header), ``unit``, and ``scale`` from the SI value to the display unit."""
    shown = objective_of(config)
    if config is None:  # the stored file no longer parses: the metric is unknown
        return shown | {"label": "objective", "unit": "", "scale": 1.0}
    m = metric(shown["metric"])
    return shown | {"label": m.header, "unit": m.display_unit, "scale": m.display_scale}


def counts_of(trials: Sequence[TrialRecord]) -> dict[str, int]:
    counts: dict[str, int] = {}
    for t in trials:
        counts[t.status] = counts.get(t.status, 0) + 1
    return counts


def progress_json(
    record: CampaignRecord, trials: Sequence[TrialRecord], config: Any, now: dt.datetime
) -> dict[str, Any]:
    """k of N, elapsed and ETA (host clock, s), best so far, fault counts, last update, rig."""
    retries = config.failure_budget.retries if config is not None else 0
    total = config.budget.max_trials if config is not None else None
    done = finished_slots(trials, retries)
    started = [t.started_at for t in trials if t.started_at is not None]
    finished = [t.finished_at for t in trials if t.finished_at is not None]
    first = min(started) if started else None
    last_commit = max(finished) if finished else None
    end = now if record.status == CampaignStatus.RUNNING else (last_commit or now)
    elapsed = (end - first).total_seconds() if first is not None else None
    walls = [t.wall_seconds for t in trials if t.wall_seconds]
    eta = None
    if record.status == CampaignStatus.RUNNING and total is not None and walls:
        eta = max(total - done, 0) * (sum(walls) / len(walls))
    objective = objective_display(config)
    limits = config.constraints if config is not None else None
    feasible = (lambda t: is_feasible(limits, t)) if limits else None  # the best feasible
    best = best_trial(list(trials), objective["direction"], feasible)
    updated = max(filter(None, [record.updated_at, last_commit]))
    return {
        "finished_slots": done,
        "max_trials": total,
        "elapsed_seconds": elapsed,
        "eta_seconds": eta,
        "best": None if best is None else _best_json(best, objective),
        "faults": {f: sum(getattr(t, f) or 0 for t in trials) for f in _FAULT_COUNTERS},
        "last_update": iso(updated),
        "rigs": [config.rig.port] if config is not None else [],
        "workers": 1,
    }


def _best_json(best: TrialRecord, objective: dict[str, Any]) -> dict[str, Any]:
    """The best trial: its objective in SI (as the CLI's) and as shown, with its label."""
    shown = None if best.objective is None else best.objective * objective["scale"]
    return {
        "index": best.index,
        "objective": best.objective,
        "display": shown,
        "unit": objective["unit"],
        "label": objective["label"],
    }


def campaigns_document(db: Any, now: dt.datetime) -> dict[str, Any]:
    """``results list --json`` plus ``progress`` per campaign."""
    store: Store = db.store
    rows = []
    for summary in store.campaign_summaries():
        record = summary["campaign"]
        row = campaign_json(record, summary["counts"], summary["lease"])
        trials = db.trials(record.id)
        row["progress"] = progress_json(record, trials, stored_config(record), now)
        rows.append(row)
    return {"database": db.shown, "campaigns": rows}


def trials_document(record: CampaignRecord, trials: Sequence[TrialRecord]) -> dict[str, Any]:
    """``results show NAME --json``."""
    doc = campaign_json(record, counts_of(trials))
    doc["objective"] = objective_of(stored_config(record))
    return {"campaign": doc, "units": UNITS, "trials": [trial_json(t) for t in trials]}


def trial_document(store: Store, name: str, trial: TrialRecord) -> dict[str, Any]:
    """``results trial NAME INDEX --json``; a trial whose arrays are damaged is still shown,
    with ``damaged`` saying what (the CLI exits 1 on it; a page should not be a 500)."""
    from orchestrator.store.errors import DamagedRecording

    try:
        arrays, damaged = store.blobs(trial.id), None
    except DamagedRecording as exc:
        arrays, damaged = {}, str(exc)
    doc = trial_detail_json(trial)
    if damaged is not None:  # only then: otherwise the document is the CLI's, key for key
        doc["damaged"] = damaged
    doc["arrays"] = {n: {"dtype": str(a.dtype), "shape": list(a.shape)} for n, a in arrays.items()}
    doc["rescores"] = [rescore_json(r) for r in store.rescores(trial.campaign_id, [trial.id])]
    return {"campaign": name, "units": UNITS, "trial": doc}


def best_so_far(trials: Sequence[TrialRecord], objective: dict[str, Any]) -> dict[str, list[Any]]:
    """Per completed trial (by index): its objective and the best up to it, in the
    objective's display unit (``objective_display``)."""
    sign = 1.0 if objective["direction"] == "maximize" else -1.0
    scale = objective["scale"]
    index, value, best = [], [], []
    current = -math.inf
    for t in sorted(trials, key=lambda t: (t.index, t.attempt)):
        if t.status != TrialStatus.COMPLETED or t.objective is None:
            continue
        current = max(current, sign * t.objective)
        index.append(t.index)
        value.append(t.objective * scale)
        best.append(sign * current * scale)
    return {"index": index, "objective": value, "best": best}
