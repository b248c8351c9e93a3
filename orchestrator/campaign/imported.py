"""Earlier trials from a file, checked against a campaign before ``results import`` stores
them: the columns and units ``results export`` writes, and the campaign's space.

The file is CSV or Parquet as ``tentacle results export`` writes it (docs/interfaces.md,
"Units": SI, the unit in every name). A row is taken when its ``status`` (if the file has
the column) is completed and it is not excluded; every taken row must give a finite
setting inside the campaign's search space (bounds, listed values, the rig's speed guard,
abandoned regions: ``SearchSpace.feasible``), the campaign's offset, and a finite value of
the campaign's objective metric. The first row that does not is refused by row and column.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import hashlib
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

from orchestrator.metric_registry import AMPLITUDE, METRICS, OFFSET, metric
from orchestrator.store.errors import AuditRefused
from orchestrator.store.imports import SCORE_COLUMNS, TRUTH_COLUMNS, ImportedTrial, ImportSource
from orchestrator.trial_state import TrialStatus

if TYPE_CHECKING:
    from orchestrator.config import CampaignConfig

SUFFIXES = {".csv": "csv", ".parquet": "parquet", ".pq": "parquet"}
FREQUENCY_COLUMN = "frequency_hz"


@dataclasses.dataclass(frozen=True)
class CheckedFile:
    source: ImportSource
    trials: list[ImportedTrial]
    skipped: dict[int, str]  # data row -> why it was left out (not completed, excluded)


def read_checked(path: Path, config: CampaignConfig) -> CheckedFile:
    """The file's trials as rows to store, or AuditRefused naming the file, row and column."""
    fmt = SUFFIXES.get(path.suffix.lower())
    if fmt is None:
        known = ", ".join(SUFFIXES)
        raise AuditRefused(f"{path}: not a file `results export` writes (suffix {known})")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise AuditRefused(f"{path}: cannot read it ({exc.strerror or exc})") from None
    records = _records(path, fmt)
    columns = set(records[0]) if records else set()
    objective = metric(config.objective.metric).json_name
    for name in (FREQUENCY_COLUMN, AMPLITUDE.json_name, objective):
        if name not in columns:
            raise AuditRefused(f"{path}: {_missing(name, columns)}")
    from orchestrator.campaign.setup import build_search_space

    space = build_search_space(config)
    trials: list[ImportedTrial] = []
    skipped: dict[int, str] = {}
    for n, rec in enumerate(records, start=1):
        why = _left_out(rec)
        if why is not None:
            skipped[n] = why
            continue
        trials.append(_trial(path, n, rec, config, space, objective))
    if not trials:
        raise AuditRefused(f"{path}: no completed trial to import ({len(records)} rows)")
    digest = hashlib.sha256(data).hexdigest()
    return CheckedFile(ImportSource(str(path.resolve()), digest, fmt), trials, skipped)


def _records(path: Path, fmt: str) -> list[dict[str, Any]]:
    import pandas as pd

    try:
        df = pd.read_csv(path) if fmt == "csv" else pd.read_parquet(path)
    except Exception as exc:  # pandas/pyarrow raise many kinds for a malformed file
        raise AuditRefused(f"{path}: not readable as {fmt} ({type(exc).__name__}: {exc})") from None
    return [dict(r) for r in df.to_dict(orient="records")]


def _missing(name: str, columns: set[str]) -> str:
    """Why a needed column is absent: another unit of it, or not there at all."""
    base = name.rsplit("_", 1)[0] if "_" in name else name
    other = sorted(c for c in columns if c != name and (c == base or c.startswith(f"{base}_")))
    if other:
        return (
            f"column {name!r} is missing; the file has {', '.join(other)} instead: "
            f"`results export` writes SI with the unit in the name ({name})"
        )
    return f"column {name!r} is missing (the columns `results export` writes)"


def _left_out(rec: dict[str, Any]) -> str | None:
    status = rec.get("status")
    if status is not None and _text(status) and _text(status) != TrialStatus.COMPLETED:
        return f"status {_text(status)}"
    excluded = rec.get("excluded")
    if excluded is not None and _text(excluded):
        return f"excluded ({_text(excluded)})"
    return None


def _trial(
    path: Path, n: int, rec: dict[str, Any], cfg: CampaignConfig, space: Any, objective: str
) -> ImportedTrial:
    def where(column: str) -> str:
        return f"{path}: row {n}, column {column!r}"

    f_hz = _number(rec, FREQUENCY_COLUMN, where)
    a_deg = _number(rec, AMPLITUDE.json_name, where) / AMPLITUDE.column_to_si
    offset_rad = _optional(rec, OFFSET.json_name, where)
    runs_at = cfg.offset_deg_for(a_deg)  # the protocol's, or the robot controller's A/2
    offset_deg = runs_at if offset_rad is None else offset_rad / OFFSET.column_to_si
    if not math.isclose(offset_deg, runs_at, rel_tol=1e-9, abs_tol=1e-9):
        raise AuditRefused(
            f"{where(OFFSET.json_name)}: offset {offset_deg:g} deg, but the campaign runs at "
            f"{runs_at:g} deg"
        )
    _check_space(space, f_hz, a_deg, where)
    value = _number(rec, objective, where)
    scores = {c: _optional(rec, c, where) for c in (*SCORE_COLUMNS, *TRUTH_COLUMNS) if c in rec}
    scores.update({m.column: _optional(rec, m.json_name, where) for m in METRICS})
    scores["objective"] = value
    duration = _optional(rec, "duration_seconds", where)
    if duration is not None and duration <= 0:
        raise AuditRefused(f"{where('duration_seconds')}: must be > 0 s, got {duration:g}")
    source = {k: rec[k] for k in ("index", "attempt", "worker") if _present(rec.get(k))}
    return ImportedTrial(
        row=n,
        frequency_hz=f_hz,
        amplitude_deg=a_deg,
        ratio=f_hz / cfg.f0_hz,
        offset_deg=runs_at,
        scores=scores,
        duration_seconds=duration,
        started_at=_instant(rec.get("started_at")),
        finished_at=_instant(rec.get("finished_at")),
        source={k: v.item() if hasattr(v, "item") else v for k, v in source.items()},
    )


def _check_space(space: Any, f_hz: float, a_deg: float, where: Any) -> None:
    """Refused unless the setting is one the campaign could have proposed (by the space's
    own feasibility, which includes the rig's speed guard), saying which rule it breaks."""
    if bool(space.feasible([f_hz, a_deg])):
        return
    (f_lo, a_lo), (f_hi, a_hi) = space.bounds
    if not f_lo - 1e-9 <= f_hz <= f_hi + 1e-9:
        why = f"{f_hz:g} Hz is outside the campaign's {f_lo:g} to {f_hi:g} Hz"
        raise AuditRefused(f"{where(FREQUENCY_COLUMN)}: {why}")
    column = where(AMPLITUDE.json_name)
    if not a_lo - 1e-9 <= a_deg <= a_hi + 1e-9:
        raise AuditRefused(
            f"{column}: {a_deg:g} deg is outside the campaign's {a_lo:g} to {a_hi:g} deg"
        )
    if not bool(space.feasible([f_hz, a_deg], check_values=False)):
        speed = 4.0 * f_hz * a_deg
        limit = space.max_speed_deg_s
        if limit is not None and not bool(space.speed_allowed(f_hz, a_deg)):
            raise AuditRefused(
                f"{column}: {a_deg:g} deg at {f_hz:g} Hz is {speed:g} deg/s, over the rig's "
                f"speed limit of {limit:g} deg/s"
            )
        raise AuditRefused(f"{column}: ({f_hz:g} Hz, {a_deg:g} deg) lies in an abandoned region")
    raise AuditRefused(f"{column}: {a_deg:g} deg is not one of the campaign's listed values")


def _present(value: Any) -> bool:
    return value is not None and not (isinstance(value, float) and math.isnan(value))


def _text(value: Any) -> str:
    return str(value).strip() if _present(value) else ""


def _optional(rec: dict[str, Any], column: str, where: Any) -> float | None:
    value: Any = rec.get(column)
    if not _present(value) or _text(value) == "":
        return None
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise AuditRefused(f"{where(column)}: not a number ({value!r})") from None
    if not math.isfinite(out):
        raise AuditRefused(f"{where(column)}: not a finite number ({value!r})")
    return out


def _number(rec: dict[str, Any], column: str, where: Any) -> float:
    out = _optional(rec, column, where)
    if out is None:
        raise AuditRefused(f"{where(column)}: empty (a number is needed)")
    return out


def _instant(value: Any) -> dt.datetime | None:
    """An export's ISO 8601 UTC instant as the store's naive UTC; None if absent or bad."""
    if not _present(value):
        return None
    try:
        stamp = dt.datetime.fromisoformat(str(value))
    except ValueError:
        return None
    if stamp.tzinfo is not None:
        stamp = stamp.astimezone(dt.UTC).replace(tzinfo=None)
    return stamp
