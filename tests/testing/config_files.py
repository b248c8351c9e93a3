"""Campaign files for the config tests: a good file, writing one, and reading its error
back at the line that holds a given text (the truth the loader's file:line is held to)."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

from orchestrator.config import load_campaign
from orchestrator.errors import UserInputError

GOOD = """\
name: t1
tentacle:
  material: dragonskin
rig:
  port: "sim://dragonskin?seed=1"
search_space:
  frequency: {min: 0.5, max: 6.0}
  amplitude_deg: {values: [10, 20, 30]}
optimiser:
  exploration_ratio: 0.8
  seed: 3
protocol:
  measured_cycles: 10
estimator:
  checkpoint: model.safetensors
budget:
  max_trials: 20
database: "sqlite:///{db}"
"""


def write(tmp_path: Path, text: str, name: str = "c.yaml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text), encoding="utf-8")
    return path


def line_of(path: Path, needle: str, nth: int = 1) -> int:
    """1-based line of the nth line containing ``needle``."""
    hits = [i for i, line in enumerate(path.read_text().splitlines(), 1) if needle in line]
    return hits[nth - 1]


def good_text(tmp_path: Path) -> str:
    return GOOD.replace("{db}", str(tmp_path / "r.db"))


def load_error(path: Path) -> str:
    with pytest.raises(UserInputError) as info:
        load_campaign(path, check_files=False)
    return str(info.value)


def error_at(tmp_path: Path, text: str, needle: str) -> str:
    """The error of the campaign file ``text``, which must begin ``PATH:LINE: `` at the
    line holding ``needle``: what it says after that."""
    path = write(tmp_path, text)
    msg = load_error(path)
    where = f"{path}:{line_of(path, needle)}: "
    assert msg.startswith(where), msg
    return msg[len(where) :]
