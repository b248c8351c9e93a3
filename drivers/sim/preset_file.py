"""Twin presets in a file: ``my-tentacle.yaml``, a base preset plus fitted values.

Written by ``tentacle twin fit`` (drivers.sim.twin_fit) and read wherever a preset name is
accepted (``sim://my-tentacle.yaml``, ``Twin.from_preset``, ``tentacle twin sweep
--preset``). The file is YAML read with ``yaml.safe_load`` and validated by pydantic: the
base preset must exist, every overridden name must be a numeric ``TwinParams`` field and the
result must pass ``TwinParams``' own checks; a bad file raises ``PresetFileError`` naming
the file and the field. Format (docs/twin-calibration.md, "Fitting the twin to a rig"):

    format: tentacle-twin-preset
    version: 1
    material: my-tentacle          # the name the twin reports (recordings' source)
    base: dragonskin               # a shipped preset; every value not listed is its
    params: {f0_hz: 3.41, drag_coefficient: 2.6, servo_gain_per_s: 231.0}
    uncertainty: {f0_hz: 0.02}     # 1-sigma, same units (optional, informative only)
    fit: {...}                     # free-form report of the fit (optional)
"""

from __future__ import annotations

import math
import os
import tempfile
from dataclasses import fields, replace
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError, field_validator

from drivers.sim.presets import PRESETS, TwinParams

FORMAT = "tentacle-twin-preset"
SUFFIXES = (".yaml", ".yml")
_NUMERIC = {f.name for f in fields(TwinParams) if f.type in ("float", float)}


class PresetFileError(ValueError):
    """A preset file that cannot be used; the message names the file and the field."""


def is_preset_file(name: str) -> bool:
    """True where a preset name is a file path (it ends in .yaml or .yml)."""
    return name.lower().endswith(SUFFIXES)


class PresetFile(BaseModel):
    """The validated content of a preset file."""

    model_config = ConfigDict(extra="forbid")

    format: Literal["tentacle-twin-preset"]
    version: Literal[1]
    material: str
    base: str
    params: dict[str, float]
    uncertainty: dict[str, float] = {}
    fit: dict[str, Any] = {}

    @field_validator("base")
    @classmethod
    def _known_base(cls, value: str) -> str:
        if value not in PRESETS:
            raise ValueError(f"must be one of {sorted(PRESETS)}, got {value!r}")
        return value

    @field_validator("material")
    @classmethod
    def _name(cls, value: str) -> str:
        if not value.strip() or not value.isprintable():
            raise ValueError("must be a non-empty printable name")
        return value

    @field_validator("params", "uncertainty")
    @classmethod
    def _fields(cls, value: dict[str, float]) -> dict[str, float]:
        for name, number in value.items():
            if name not in _NUMERIC:
                raise ValueError(f"{name!r} is not a numeric twin parameter")
            if not math.isfinite(number):
                raise ValueError(f"{name!r} must be finite, got {number!r}")
        return value

    def twin_params(self) -> TwinParams:
        """The base preset with the file's values; TwinParams' own checks apply."""
        values: dict[str, Any] = dict(self.params)
        return replace(PRESETS[self.base], material=self.material, **values)


def load_preset_file(path: str | os.PathLike[str]) -> PresetFile:
    """Read and validate a preset file; PresetFileError names the file and what is wrong."""
    where = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise PresetFileError(f"twin preset file {where}: cannot read it ({exc})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise PresetFileError(f"twin preset file {where}: not valid YAML ({exc})") from None
    if not isinstance(data, dict):
        raise PresetFileError(f"twin preset file {where}: must be a mapping of fields")
    try:
        preset = PresetFile.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        field = ".".join(str(part) for part in err["loc"]) or "(top level)"
        raise PresetFileError(f"twin preset file {where}: field {field}: {err['msg']}") from None
    try:
        preset.twin_params()
    except ValueError as exc:
        raise PresetFileError(f"twin preset file {where}: {exc}") from None
    return preset


def preset_params(name: str) -> TwinParams:
    """TwinParams of a shipped preset name or of a preset file path."""
    if is_preset_file(name):
        return load_preset_file(name).twin_params()
    if name not in PRESETS:
        raise ValueError(f"material must be one of {sorted(PRESETS)} or a .yaml file, got {name!r}")
    return PRESETS[name]


def write_preset_file(path: str | os.PathLike[str], preset: PresetFile) -> None:
    """Write ``preset`` atomically (a temporary file renamed into place)."""
    target = Path(path)
    text = yaml.safe_dump(preset.model_dump(), sort_keys=False)
    fd, tmp = tempfile.mkstemp(dir=target.parent or ".", prefix=f".{target.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            handle.write(text)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
