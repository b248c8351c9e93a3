"""The sensor recording a labelled video is paired with (``tentacle label --recording REC``).

REC is a ``.npz`` archive of plain arrays (read with ``allow_pickle=False``), either

- a *sensor recording*: ``t_s`` (n,) device time, ``pressure_kpa`` (n, k),
  ``measured_angle_rad`` (n,), and an optional ``metadata_json`` string with
  ``sample_rate_hz``, ``channels``, ``length_m``, ``material``, ``source``
  (``save_sensor_recording`` writes one from a ``drivers.recording.Recording`` or any object
  with those attribute names), or
- a shape dataset (docs/dataset-format.md), whose sensor part is used and labels ignored
  (e.g. a twin dataset whose labels are to be replaced by the video's).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from estimators.dataset import read_npz

FORMAT_NAME = "tentacle-sensor-recording"


class RecordingLike(Protocol):
    t_s: NDArray[np.float64]
    pressure_kpa: NDArray[np.float64]
    measured_angle_rad: NDArray[np.float64]
    sample_rate_hz: float
    channels: tuple[str, ...]
    length_m: float


@dataclass(frozen=True)
class SensorRecording:
    t_s: NDArray[np.float64]  # (n,) device time, strictly increasing
    pressure_kpa: NDArray[np.float64]  # (n, k)
    measured_angle_rad: NDArray[np.float64]  # (n,)
    sample_rate_hz: float
    channels: tuple[str, ...] = ("p1", "p2", "p3")
    length_m: float | None = None
    material: str | None = None
    metadata: dict[str, Any] = field(default_factory=dict)
    sync_on: NDArray[np.bool_] | None = None  # (n,) the rig's sync LED lit at the sample

    def __post_init__(self) -> None:
        n = self.t_s.shape[0] if self.t_s.ndim == 1 else -1
        if n < 2:
            raise ValueError(f"t_s must be 1-D with >= 2 samples, got shape {self.t_s.shape}")
        if self.pressure_kpa.shape != (n, len(self.channels)):
            raise ValueError(
                f"pressure_kpa has shape {self.pressure_kpa.shape}, "
                f"expected ({n}, {len(self.channels)})"
            )
        if self.measured_angle_rad.shape != (n,):
            raise ValueError(
                f"measured_angle_rad has shape {self.measured_angle_rad.shape}, expected ({n},)"
            )
        for name in ("t_s", "pressure_kpa", "measured_angle_rad"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"{name} contains NaN or infinite values")
        if np.any(np.diff(self.t_s) <= 0):
            raise ValueError("t_s must be strictly increasing")
        if not self.sample_rate_hz > 0:
            raise ValueError(f"sample_rate_hz must be > 0, got {self.sample_rate_hz!r}")
        if self.sync_on is not None and self.sync_on.shape != (n,):
            raise ValueError(f"sync_on has shape {self.sync_on.shape}, expected ({n},)")


def save_sensor_recording(recording: RecordingLike, path: str | Path, **metadata: Any) -> Path:
    """Write the sensor part of a recording (a drivers Recording or alike) as REC; with
    the protocol's ``sample_flags`` (bit 0: the sync LED lit), also ``sync_on``."""
    path = Path(path)
    meta = {
        "format": FORMAT_NAME,
        "sample_rate_hz": float(recording.sample_rate_hz),
        "channels": list(recording.channels),
        "length_m": float(recording.length_m),
        **metadata,
    }
    arrays: dict[str, Any] = {
        "t_s": np.asarray(recording.t_s, dtype=np.float64),
        "pressure_kpa": np.asarray(recording.pressure_kpa, dtype=np.float64),
        "measured_angle_rad": np.asarray(recording.measured_angle_rad, dtype=np.float64),
        "metadata_json": np.array(json.dumps(meta, sort_keys=True)),
    }
    flags = getattr(recording, "sample_flags", None)
    if flags is not None:
        arrays["sync_on"] = (np.asarray(flags) & 1).astype(bool)
    tmp = path.with_name(path.name + ".partial")
    with open(tmp, "wb") as fh:
        np.savez_compressed(fh, **arrays)
    tmp.replace(path)
    return path


def load_sensor_recording(path: str | Path) -> SensorRecording:
    """Read REC (a sensor recording or a shape dataset); ValueError names file and field."""
    path = Path(path)
    data = read_npz(path, "recording")
    meta: dict[str, Any] = {}
    if "metadata_json" in data:
        try:
            meta = json.loads(str(data["metadata_json"]))
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}: metadata_json is not valid JSON ({exc})") from None
    if "sensor_t_s" in data:  # a shape dataset: take its sensor part
        names = ("sensor_t_s", "pressure_kpa", "base_angle_rad")
    else:
        names = ("t_s", "pressure_kpa", "measured_angle_rad")
    missing = [n for n in names if n not in data]
    if missing:
        raise ValueError(
            f"{path}: recording lacks field(s) {', '.join(missing)} (a sensor recording needs "
            "t_s, pressure_kpa, measured_angle_rad)"
        )
    t, p, a = (data[n].astype(np.float64) for n in names)
    rate = meta.get("sample_rate_hz")
    if rate is None:
        rate = 1.0 / float(np.median(np.diff(t))) if t.size >= 2 else 0.0
    channels = tuple(meta.get("channels", [f"p{i + 1}" for i in range(p.shape[-1])]))
    try:
        return SensorRecording(
            t_s=t,
            pressure_kpa=p,
            measured_angle_rad=a,
            sample_rate_hz=float(rate),
            channels=channels,
            length_m=float(meta["length_m"]) if "length_m" in meta else None,
            material=meta.get("material"),
            metadata=meta,
            sync_on=data["sync_on"].astype(bool) if "sync_on" in data else None,
        )
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
