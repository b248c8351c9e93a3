"""numpy arrays as ``.npy`` bytes, never pickled, and dataclasses of arrays as blob sets.

``np.save(allow_pickle=False)`` refuses object arrays, so nothing that could execute code on
load is ever written; ``np.load(allow_pickle=False)`` refuses it on read as well.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

NPY_MAGIC = b"\x93NUMPY"


def encode_npy(array: Any) -> bytes:
    """The ``.npy`` bytes of an array; ValueError for object arrays (they would need pickle)."""
    arr = np.asarray(array)
    if arr.dtype.hasobject:
        raise ValueError(
            f"array of dtype {arr.dtype} holds Python objects; only plain numeric arrays "
            "are stored (no pickle)"
        )
    buf = io.BytesIO()
    np.save(buf, arr, allow_pickle=False)
    return buf.getvalue()


def decode_npy(data: bytes) -> NDArray[Any]:
    """The array in ``.npy`` bytes; ValueError when they hold a pickle or are not ``.npy``."""
    if not bytes(data[:6]) == NPY_MAGIC:
        raise ValueError("blob is not a .npy array (bad magic bytes); refused")
    try:
        return np.load(io.BytesIO(data), allow_pickle=False)
    except ValueError as exc:
        raise ValueError(f"blob refused: {exc}") from None
    except (OSError, EOFError) as exc:
        raise ValueError(f"blob is not a .npy array: {exc}") from None


def jsonable(value: Any) -> Any:
    """Plain JSON types for numpy scalars/arrays, tuples and dataclasses; NaN/inf become None."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.generic):
        return jsonable(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if value is None or isinstance(value, bool | int | float | str):
        return value
    return str(value)


def dumps(value: Any) -> str:
    return json.dumps(jsonable(value), sort_keys=True, allow_nan=False)


def split_arrays(obj: Any, prefix: str) -> tuple[dict[str, NDArray[Any]], dict[str, Any]]:
    """Split a dataclass (or mapping) into ``{prefix.field: array}`` and its other fields.

    Nested dataclasses are left to the caller (they appear in the second dict as dicts).
    """
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        items = {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}
    elif isinstance(obj, Mapping):
        items = dict(obj)
    else:
        items = {k: v for k, v in vars(obj).items() if not k.startswith("_")}
    arrays: dict[str, NDArray[Any]] = {}
    rest: dict[str, Any] = {}
    for name, value in items.items():
        if isinstance(value, np.ndarray):
            arrays[f"{prefix}.{name}"] = value
        else:
            rest[name] = value
    return arrays, rest
