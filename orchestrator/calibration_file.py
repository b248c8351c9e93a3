"""The rig's calibration file: YAML keyed by the rig's identity (IDENTIFY), with the date.

Written by ``tentacle rig calibrate``; the raw data lie beside it in ``NAME.npz`` (numpy
arrays, no pickle). A file holds one entry per rig identity, so two boards never share one.
"""

from __future__ import annotations

import datetime as dt
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

DEFAULT_MAX_AGE_DAYS = 30.0


def identity_key(ident: Any) -> str:
    """The rig's identity as one string: firmware, protocol, ADC width, rate, channels."""
    return (
        f"{ident.firmware} | protocol {ident.protocol_version} | {ident.adc_bits}-bit ADC | "
        f"{ident.max_rate_hz} Hz | {','.join(ident.channels)}"
    )


def read(path: Path) -> dict[str, Any]:
    """The file's entries by identity; ValueError naming the file for anything else."""
    if not path.is_file():
        return {}
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise ValueError(f"{path}: not a calibration file: {exc}") from None
    if data is None:
        return {}
    if not isinstance(data, dict) or not isinstance(data.get("rigs", {}), dict):
        raise ValueError(f"{path}: not a calibration file (expected a 'rigs:' mapping)")
    return dict(data.get("rigs", {}))


def write(
    path: Path,
    identity: str,
    port: str,
    steps: dict[str, dict[str, Any]],
    raw: dict[str, NDArray[Any]],
    now: dt.datetime | None = None,
) -> None:
    """Add (or update) this rig's entry, the steps merged into what it had; atomic."""
    rigs = read(path)
    entry = dict(rigs.get(identity, {}))
    stamp = (now or dt.datetime.now(dt.UTC)).replace(microsecond=0).isoformat()
    entry.update({"date": stamp, "port": port})
    entry.setdefault("steps", {}).update({k: {**v, "date": stamp} for k, v in steps.items()})
    entry["raw_data"] = raw_path(path).name
    rigs[identity] = entry
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = _old_arrays(raw_path(path))
    arrays.update(raw)
    _atomic(raw_path(path), lambda f: np.savez_compressed(f, allow_pickle=False, **arrays))
    text = yaml.safe_dump({"rigs": rigs}, sort_keys=False, allow_unicode=False)
    _atomic(path, lambda f: f.write(text.encode("utf-8")))


def _old_arrays(path: Path) -> dict[str, NDArray[Any]]:
    if not path.is_file():
        return {}
    with np.load(path, allow_pickle=False) as old:
        return {k: old[k] for k in old.files}


def raw_path(path: Path) -> Path:
    return path.with_suffix(".npz")


def _atomic(path: Path, write_to: Any) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "wb") as f:
            write_to(f)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def warnings_for(
    path: Path, identity: str, now: dt.datetime, max_age_days: float = DEFAULT_MAX_AGE_DAYS
) -> list[str]:
    """What a campaign should be told about this rig's calibration in ``path``."""
    rigs = read(path)
    if not rigs:
        return [f"{path}: no calibration file there (`tentacle rig calibrate PORT --file ...`)"]
    if identity not in rigs:
        others = ", ".join(repr(k) for k in rigs) or "none"
        return [f"{path}: no calibration for this rig ({identity!r}); the file has {others}"]
    date = dt.datetime.fromisoformat(str(rigs[identity]["date"]))
    age = (now - date).total_seconds() / 86400.0
    if age > max_age_days:
        return [
            f"{path}: this rig's calibration is {age:.0f} days old (max_age_days {max_age_days:g})"
        ]
    return []


def campaign_path(config: Any) -> Path | None:
    """The campaign's ``rig.calibration_file``, relative to the campaign file; or None."""
    if config.rig.calibration_file is None:
        return None
    path = Path(config.rig.calibration_file).expanduser()
    if not path.is_absolute() and config.source is not None:
        path = Path(config.source).parent / path
    return path


def for_campaign(
    config: Any, identity: Any, now: dt.datetime | None = None
) -> tuple[float | None, list[str]]:
    """The counts per newton the campaign should use from its calibration file (None: keep
    its own) and the warnings to print; ValueError naming the file for a damaged one."""
    path = campaign_path(config)
    if path is None:
        return None, []
    key = identity_key(identity)
    rigs = read(path)
    now = now or dt.datetime.now(dt.UTC)
    notes = warnings_for(path, key, now, config.rig.calibration_max_age_days)
    if config.rig.calibration.load.counts_per_newton is not None:
        return None, notes  # the campaign file states it: that wins
    load = rigs.get(key, {}).get("steps", {}).get("load", {})
    cpn = load.get("counts_per_newton")
    return (float(cpn) if isinstance(cpn, int | float) and cpn > 0 else None), notes
