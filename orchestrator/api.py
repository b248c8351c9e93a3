"""The Python face of the results database, for notebooks: pandas DataFrames and arrays.

    from orchestrator import api
    df = api.trials_dataframe("dry-run")                 # ./results.db
    df = api.trials_dataframe("dry-run", db="sqlite:///elsewhere.db")
    arrays = api.trial_arrays("dry-run", 3)              # {"recording.t_s": ndarray, ...}

Every function opens the database for reading (it never creates one) and closes it again;
a missing database or campaign raises ``orchestrator.errors.UserInputError`` naming it.
Values are SI and every column name carries its unit (docs/interfaces.md, "Units"): the
setting as ``frequency_hz``, ``amplitude_rad`` and ``offset_rad`` (radians, although the
campaign file gives degrees), ``ratio`` (f/f0), the scores ``twi``, ``tip_deflection_rad``,
``thrust_mean_n`` and ``thrust_std_n``, the twin's truth ``truth_twi``,
``truth_tip_deflection_rad`` and ``truth_thrust_mean_n`` (empty on hardware), times
``duration_seconds`` and ``wall_seconds``, and ``started_at``/``finished_at`` as UTC
timestamps. ``trials_dataframe``'s columns are the export's (docs/schema.md).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

from orchestrator.errors import UserInputError
from orchestrator.trial_state import TrialStatus

if TYPE_CHECKING:
    import pandas as pd
    from numpy.typing import NDArray

    from orchestrator.store import CampaignRecord, Store

DEFAULT_DB = "sqlite:///results.db"
EXPORT_FORMATS: tuple[str, ...] = ("csv", "json", "parquet")


def _url(db: str) -> str:
    from orchestrator.database_url import cli_db_url

    return cli_db_url(db)  # a plain path is SQLite; an in-memory database holds no results


@contextmanager
def open_results(db: str = DEFAULT_DB) -> Iterator[Store]:
    """An existing results database (UserInputError when missing or unusable)."""
    from orchestrator.store import Store, StoreError

    try:
        store = Store.open(_url(db), create=False, readonly=True)
    except StoreError as exc:
        raise UserInputError(f"--db {db}: {exc}") from None
    try:
        yield store
    finally:
        store.close()


def _campaign(store: Store, name: str) -> CampaignRecord:
    record = store.get_campaign(name)
    if record is None:
        known = ", ".join(c.name for c in store.list_campaigns()) or "none"
        raise UserInputError(f"no campaign named {name!r} (campaigns here: {known})")
    return record


def campaigns_dataframe(db: str = DEFAULT_DB) -> pd.DataFrame:
    """One row per campaign: name, status, hash, version, times and trial counts."""
    import pandas as pd

    from orchestrator.store.views import campaign_json

    with open_results(db) as store:
        rows = []
        for s in store.campaign_summaries():
            row = campaign_json(s["campaign"], s["counts"], s["lease"])
            by = row.pop("trials_by_status")
            row.update({f"n_{k}": v for k, v in by.items()})
            rows.append(row)
    return pd.DataFrame(rows)


def trials_dataframe(name: str, db: str = DEFAULT_DB) -> pd.DataFrame:
    """One row per trial attempt, ordered by index: setting, scores, truth, times, faults."""
    import pandas as pd

    from orchestrator.store.views import flat_trial_row

    with open_results(db) as store:
        record = _campaign(store, name)
        rows = [flat_trial_row(t) for t in store.trials(record.id)]
    df = pd.DataFrame(rows)
    for col in ("started_at", "finished_at"):
        if col in df:
            df[col] = pd.to_datetime(df[col], utc=True)
    return df


def rescores_dataframe(name: str, db: str = DEFAULT_DB) -> pd.DataFrame:
    """The re-scores of a campaign's trials, one row per (trial, estimator)."""
    import pandas as pd

    from orchestrator.store.views import rescore_json

    with open_results(db) as store:
        record = _campaign(store, name)
        index_of = {t.id: (t.index, t.attempt) for t in store.trials(record.id)}
        rows = []
        for r in store.rescores(record.id):
            row = {"index": index_of[r.trial_id][0], "attempt": index_of[r.trial_id][1]}
            row.update(rescore_json(r))
            rows.append(row)
    return pd.DataFrame(rows)


def trial_arrays(
    name: str, index: int, db: str = DEFAULT_DB, attempt: int | None = None
) -> dict[str, NDArray[Any]]:
    """Every stored array of one trial (recording, shape, truth, rescores), by blob name."""
    with open_results(db) as store:
        record = _campaign(store, name)
        t = store.trial_by_index(record.id, index, attempt)
        if t is None:
            raise UserInputError(f"campaign {name!r} has no trial {index}")
        return store.blobs(t.id)


def load_recording(name: str, index: int, db: str = DEFAULT_DB, attempt: int | None = None) -> Any:
    """The trial's drivers.recording.Recording, rebuilt from its raw blobs (or None)."""
    with open_results(db) as store:
        record = _campaign(store, name)
        t = store.trial_by_index(record.id, index, attempt)
        if t is None:
            raise UserInputError(f"campaign {name!r} has no trial {index}")
        return store.load_recording(t.id)


def export_bytes(name: str, fmt: str, db: str = DEFAULT_DB) -> tuple[bytes, int]:
    """The trials table as csv, json (a list of records) or parquet bytes; and the row count."""
    if fmt not in EXPORT_FORMATS:
        raise ValueError(f"fmt: expected one of {EXPORT_FORMATS}, got {fmt!r}")
    if fmt == "json":
        # The json module writes the shortest repr that reads back to the same double;
        # pandas' writer rounds to 10 digits by default.
        from orchestrator.store.blobs import jsonable
        from orchestrator.store.views import flat_trial_row

        with open_results(db) as store:
            rows = [flat_trial_row(t) for t in store.trials(_campaign(store, name).id)]
        text = json.dumps(jsonable(rows), indent=2, allow_nan=False) + "\n"
        return text.encode("utf-8"), len(rows)
    df = trials_dataframe(name, db)
    if fmt == "csv":
        return df.to_csv(index=False).encode("utf-8"), len(df)
    return df.to_parquet(index=False), len(df)


def export_trials(
    name: str, out: str | Path, fmt: str, db: str = DEFAULT_DB, *, force: bool = False
) -> int:
    """Write the trials table to ``out`` (``-``: stdout); the row count.

    ``out`` must be new (or ``force``), never the database itself; the file is written whole
    or not at all (orchestrator/reports/export.py).
    """
    from orchestrator.reports import export

    target = export.check_target(str(out), force=force, protected=export.sqlite_files(_url(db)))
    data, n = export_bytes(name, fmt, db)
    if target is None:
        export.write_stdout(data, fmt)
    else:
        export.write_atomically(target, data)
    return n


def _with_twi(config: Any, field: str | None, frame: str | None) -> Any:
    """``config`` with its TWI definition replaced by the options given (checked)."""
    from orchestrator.config import TwiConfig

    if field is None and frame is None:
        return config
    try:
        twi = TwiConfig.model_validate(
            {"field": field or config.twi.field, "frame": frame or config.twi.frame}
        )
    except ValueError:
        raise UserInputError(
            f"--twi-field/--twi-frame: expected displacement, angle or curvature and lab or "
            f"root, got {field!r} and {frame!r}"
        ) from None
    return config.model_copy(update={"twi": twi})


def rescore_campaign(
    store: Store,
    record: CampaignRecord,
    estimator: str | None,
    *,
    twi_field: str | None = None,
    twi_frame: str | None = None,
) -> dict[str, Any]:
    """Re-estimate every stored recording of a campaign and re-score it.

    ``estimator`` is another checkpoint, or None for the campaign's own. The TWI is taken
    under the campaign file's ``twi`` definition (today's defaults when the stored file did
    not name one: an older campaign is so recomputed under the project's current
    definition), or under ``twi_field``/``twi_frame`` when given. The new scores go to the
    ``rescores`` table beside the originals, never over them, and name their definition.
    The scoring is the loop's own (``orchestrator.campaign.trial_measure.score``).
    """
    import numpy as np

    from estimators.estimator import FrozenEstimator
    from orchestrator.campaign.trial_measure import score
    from orchestrator.config import config_from_stored
    from orchestrator.store.errors import DamagedRecording

    config = config_from_stored(record.yaml_text, f"campaign {record.name!r} (stored)")
    config = _with_twi(config, twi_field, twi_frame)
    if estimator is None:  # the campaign's own, as its trials were scored
        from orchestrator.campaign.estimator_choice import pin_stored_estimator

        estimator = pin_stored_estimator(store, record, config).estimator_name
    try:
        est = FrozenEstimator.load(estimator)
    except (ValueError, OSError) as exc:
        raise UserInputError(f"--estimator {estimator}: {exc}") from None
    done: list[dict[str, Any]] = []
    skipped: list[int] = []
    damaged: list[dict[str, Any]] = []
    results = []
    # Every trial is re-scored before anything is written: an estimator that fails on one
    # recording is refused without leaving half a rescore behind.
    for t in store.trials(record.id):
        if t.status != TrialStatus.COMPLETED:
            continue
        try:
            recording = store.load_recording(t.id)
        except DamagedRecording as exc:  # reported by name; the other trials go on
            damaged.append({"index": t.index, "attempt": t.attempt, "error": str(exc)})
            continue
        if recording is None:
            skipped.append(t.index)
            continue
        try:
            shape = est.estimate(recording)
            if not np.all(np.isfinite(shape.coords)):
                raise ValueError("its output is not finite (NaN or inf)")
            scores = score(recording, shape, config.twi)
        except ValueError as exc:
            raise UserInputError(
                f"--estimator {estimator}: cannot re-score trial {t.index} of "
                f"{record.name!r}: {exc}; nothing was written"
            ) from None
        results.append((t, shape, scores))
    for t, shape, scores in results:
        done.append(_store_rescore(store, record, config, est, str(estimator), t, shape, scores))
    return {
        "campaign": record.name,
        "estimator": str(estimator),
        "estimator_hash": est.content_hash,
        "twi_field": config.twi.field,
        "twi_frame": config.twi.frame,
        "trials": done,
        "skipped": skipped,
        "damaged": damaged,
    }


def _store_rescore(
    store: Store,
    record: CampaignRecord,
    config: Any,
    est: Any,
    estimator_name: str,
    t: Any,
    shape: Any,
    scores: Any,
) -> dict[str, Any]:
    """Write one trial's rescore; the original and the new scores side by side."""
    from orchestrator.campaign.trial_measure import objective_of
    from orchestrator.store.views import rescore_json

    objective = objective_of(config, scores)
    rid = store.add_rescore(
        t.id,
        est.content_hash,
        estimator_name,
        scores=scores,
        objective=None if objective is None or not math.isfinite(objective) else objective,
        shape=shape,
    )
    (new,) = [r for r in store.rescores(record.id, [t.id]) if r.id == rid]
    return {
        "index": t.index,
        "attempt": t.attempt,
        "original": {
            "estimator_hash": t.estimator_hash,
            "objective": t.objective,
            "twi": t.twi,
            "tip_deflection_rad": t.tip_deflection_rad,
            "thrust_mean_n": t.thrust_mean_n,
        },
        "rescored": rescore_json(new),
    }
