"""Frozen checkpoints: safetensors tensors plus one JSON document, identified by a hash.

The file is read only by safetensors (a fixed header of JSON and raw little-endian arrays):
nothing in it can execute code. The content hash is SHA-256 over every tensor (name, dtype,
shape, bytes) and the canonical JSON metadata; it is stored beside them and verified on load,
so a flipped byte or an edited field is refused. numpy only: ``tentacle estimator info``
reads a checkpoint without importing torch.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from safetensors import SafetensorError
from safetensors.numpy import load, save

FORMAT_NAME = "tentacle-shape-estimator"
FORMAT_VERSION = 1
_META_KEY = "tentacle"
_HASH_KEY = "content_hash"


@dataclass(frozen=True)
class Checkpoint:
    tensors: dict[str, NDArray[np.float32]]
    metadata: dict[str, Any]
    content_hash: str


def content_hash(tensors: dict[str, NDArray[Any]], metadata: dict[str, Any]) -> str:
    """SHA-256 over the tensors and the canonical metadata JSON."""
    h = hashlib.sha256(FORMAT_NAME.encode())
    for name in sorted(tensors):
        a = np.ascontiguousarray(tensors[name])
        h.update(name.encode())
        h.update(str(a.dtype).encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    h.update(_canonical(metadata).encode())
    return h.hexdigest()


def _canonical(metadata: dict[str, Any]) -> str:
    return json.dumps(metadata, sort_keys=True, separators=(",", ":"), allow_nan=False)


def save_checkpoint(
    path: str | Path, tensors: dict[str, NDArray[Any]], metadata: dict[str, Any]
) -> str:
    """Write atomically; returns the content hash. Metadata gets format and version fields."""
    meta = {**metadata, "format": FORMAT_NAME, "version": FORMAT_VERSION}
    arrays = {k: np.ascontiguousarray(v) for k, v in tensors.items()}
    digest = content_hash(arrays, meta)
    # One metadata entry only: safetensors writes its metadata map in no fixed order, and a
    # single entry keeps the file's bytes reproducible.
    doc = _canonical({"metadata": meta, _HASH_KEY: digest})
    blob = save(arrays, metadata={_META_KEY: doc})
    path = Path(path)
    tmp = path.with_name(path.name + ".partial")
    tmp.write_bytes(blob)
    tmp.replace(path)
    return digest


def load_checkpoint(path: str | Path) -> Checkpoint:
    """Read and verify a checkpoint; anything not a genuine, untouched one is a ValueError."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such checkpoint file")
    return parse_checkpoint(path.read_bytes(), str(path))


def parse_checkpoint(blob: bytes, where: str = "checkpoint") -> Checkpoint:
    try:
        tensors = load(blob)
        header_len = int.from_bytes(blob[:8], "little")
        header = json.loads(blob[8 : 8 + header_len])
    except (SafetensorError, ValueError, UnicodeDecodeError) as exc:
        raise ValueError(f"{where}: not a safetensors checkpoint ({exc})") from exc
    extra = header.get("__metadata__") or {}
    if _META_KEY not in extra:
        raise ValueError(f"{where}: safetensors file without tentacle estimator metadata")
    try:
        doc = json.loads(extra[_META_KEY])
        meta, stored = doc["metadata"], str(doc[_HASH_KEY])
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise ValueError(f"{where}: estimator metadata is not valid ({exc})") from exc
    if not isinstance(meta, dict) or meta.get("format") != FORMAT_NAME:
        raise ValueError(f"{where}: not a {FORMAT_NAME} checkpoint")
    if meta.get("version") != FORMAT_VERSION:
        raise ValueError(
            f"{where}: checkpoint format version {meta.get('version')!r}, this code reads "
            f"version {FORMAT_VERSION}"
        )
    for name, a in tensors.items():
        if a.dtype != np.float32:
            raise ValueError(f"{where}: tensor {name!r} has dtype {a.dtype}, expected float32")
    digest = content_hash(tensors, meta)
    if digest != stored:
        raise ValueError(
            f"{where}: content hash mismatch (stored {stored[:12]}..., computed "
            f"{digest[:12]}...): the file was modified after it was frozen; refusing it"
        )
    return Checkpoint(tensors=tensors, metadata=meta, content_hash=digest)
