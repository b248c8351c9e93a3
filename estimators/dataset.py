"""The shape-estimator training dataset: one file per recording session.

Written by the twin (``tentacle twin dataset``) and by the video-labelling pipeline
(``tentacle label``); read by ``tentacle estimator train/evaluate``. A dataset is a NumPy
``.npz`` archive of plain numeric arrays plus one JSON string, loaded with
``allow_pickle=False`` so a file can never execute code. See docs/dataset-format.md.

Two clocks live side by side and are *not* resampled here: the sensor clock (device
timestamps, ``sensor_t_s``) and the camera clock (``label_t_s``, already expressed on the
device clock by the labelling pipeline's synchronisation step). Resampling between them is
the estimator's job.
"""

from __future__ import annotations

import hashlib
import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

FORMAT_NAME = "tentacle-shape-dataset"
FORMAT_VERSION = 1
MATERIALS = ("dragonskin", "ecoflex", "other")


@dataclass(frozen=True)
class ShapeDataset:
    """Pressure sequence on the sensor clock and shape labels on the camera clock."""

    sensor_t_s: NDArray[np.float64]  # (n,) device time, strictly increasing
    pressure_kpa: NDArray[np.float64]  # (n, k) absolute pressure per channel
    base_angle_rad: NDArray[np.float64]  # (n,) measured servo angle on the sensor clock
    label_t_s: NDArray[np.float64]  # (m,) camera frame times on the device clock
    label_q: NDArray[np.float64]  # (m, 2) affine curvature q1, q2 (rad), root frame
    label_poly_c: NDArray[np.float64]  # (m, 3) polynomial c1, c2, c3 (see estimators.shape)
    label_valid: NDArray[np.bool_]  # (m,) False where the labeller flagged the frame
    length_m: float
    material: str
    sample_rate_hz: float
    camera_fps: float
    channels: tuple[str, ...] = ("p1", "p2", "p3")
    provenance: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n, m = self.sensor_t_s.shape[0], self.label_t_s.shape[0]
        k = len(self.channels)
        expected = {
            "sensor_t_s": (n,),
            "pressure_kpa": (n, k),
            "base_angle_rad": (n,),
            "label_t_s": (m,),
            "label_q": (m, 2),
            "label_poly_c": (m, 3),
            "label_valid": (m,),
        }
        for name, shape in expected.items():
            got = getattr(self, name).shape
            if got != shape:
                raise ValueError(f"dataset field {name!r} has shape {got}, expected {shape}")
        for name in ("sensor_t_s", "pressure_kpa", "base_angle_rad", "label_t_s"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"dataset field {name!r} contains NaN or infinite values")
        valid = self.label_valid
        for name in ("label_q", "label_poly_c"):
            if not np.all(np.isfinite(getattr(self, name)[valid])):
                raise ValueError(f"dataset field {name!r} has NaN/inf in frames marked valid")
        if n < 2 or np.any(np.diff(self.sensor_t_s) <= 0):
            raise ValueError("dataset field 'sensor_t_s' must be strictly increasing, n >= 2")
        if m >= 2 and np.any(np.diff(self.label_t_s) <= 0):
            raise ValueError("dataset field 'label_t_s' must be strictly increasing")
        if not self.length_m > 0:
            raise ValueError(f"dataset length_m must be > 0, got {self.length_m!r}")
        if not self.sample_rate_hz > 0 or not self.camera_fps > 0:
            raise ValueError("dataset sample_rate_hz and camera_fps must be > 0")

    @property
    def duration_s(self) -> float:
        return float(self.sensor_t_s[-1] - self.sensor_t_s[0])

    def metadata(self) -> dict[str, Any]:
        return {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "length_m": float(self.length_m),
            "material": self.material,
            "sample_rate_hz": float(self.sample_rate_hz),
            "camera_fps": float(self.camera_fps),
            "channels": list(self.channels),
            "provenance": self.provenance,
        }

    def content_hash(self) -> str:
        """SHA-256 over the arrays and metadata: identifies the data a model was trained on."""
        h = hashlib.sha256()
        for name in _ARRAY_FIELDS:
            a = np.ascontiguousarray(getattr(self, name))
            h.update(name.encode())
            h.update(str(a.dtype).encode())
            h.update(str(a.shape).encode())
            h.update(a.tobytes())
        h.update(json.dumps(self.metadata(), sort_keys=True).encode())
        return h.hexdigest()


_ARRAY_FIELDS = (
    "sensor_t_s",
    "pressure_kpa",
    "base_angle_rad",
    "label_t_s",
    "label_q",
    "label_poly_c",
    "label_valid",
)


def save_dataset(dataset: ShapeDataset, path: str | Path) -> Path:
    """Write atomically (temporary file then rename): a crash never leaves half a dataset."""
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_suffix(path.suffix + ".npz") if path.suffix else path.with_suffix(".npz")
    arrays = {name: np.ascontiguousarray(getattr(dataset, name)) for name in _ARRAY_FIELDS}
    arrays["metadata_json"] = np.array(json.dumps(dataset.metadata(), sort_keys=True))
    tmp = path.with_name(path.name + ".partial")
    with open(tmp, "wb") as fh:
        # numpy's stub reads **arrays as possibly holding its allow_pickle flag; it does not.
        np.savez_compressed(fh, **arrays)  # type: ignore[arg-type]
    tmp.replace(path)
    return path


def read_npz(path: Path, what: str) -> dict[str, NDArray[Any]]:
    """Every array of an ``.npz`` file, never unpickled; ValueErrors name the file.

    ``what`` ("dataset", "recording") words the messages. Shared by every reader of the
    project's ``.npz`` files so they refuse bad files the same way.
    """
    if not path.is_file():
        raise ValueError(f"{path}: no such {what} file")
    if not zipfile.is_zipfile(path):
        # np.load would call any other file a pickle, which misleads more than it helps.
        raise ValueError(f"{path}: not a .npz archive (numpy's savez format)")
    try:
        with np.load(path, allow_pickle=False) as archive:
            return {name: archive[name] for name in archive.files}
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: not a readable .npz {what} ({exc})") from exc


def load_dataset(path: str | Path) -> ShapeDataset:
    """Read and validate a dataset file; errors name the file and the field at fault."""
    path = Path(path)
    contents = read_npz(path, "dataset")
    missing = [name for name in (*_ARRAY_FIELDS, "metadata_json") if name not in contents]
    if missing:
        raise ValueError(f"{path}: dataset lacks field(s) {', '.join(missing)}")
    try:
        meta = json.loads(str(contents["metadata_json"]))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: metadata_json is not valid JSON ({exc})") from exc
    if meta.get("format") != FORMAT_NAME:
        raise ValueError(f"{path}: not a {FORMAT_NAME} file (format={meta.get('format')!r})")
    if meta.get("version") != FORMAT_VERSION:
        raise ValueError(
            f"{path}: dataset format version {meta.get('version')!r}, this code reads "
            f"version {FORMAT_VERSION}"
        )
    try:
        return ShapeDataset(
            sensor_t_s=contents["sensor_t_s"].astype(np.float64),
            pressure_kpa=contents["pressure_kpa"].astype(np.float64),
            base_angle_rad=contents["base_angle_rad"].astype(np.float64),
            label_t_s=contents["label_t_s"].astype(np.float64),
            label_q=contents["label_q"].astype(np.float64),
            label_poly_c=contents["label_poly_c"].astype(np.float64),
            label_valid=contents["label_valid"].astype(bool),
            length_m=float(meta["length_m"]),
            material=str(meta["material"]),
            sample_rate_hz=float(meta["sample_rate_hz"]),
            camera_fps=float(meta["camera_fps"]),
            channels=tuple(meta["channels"]),
            provenance=dict(meta.get("provenance", {})),
        )
    except KeyError as exc:
        raise ValueError(f"{path}: metadata lacks key {exc}") from exc
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from exc
