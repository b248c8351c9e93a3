"""A training session's plan (``tentacle rig record PLAN.yaml``): the waves to play.

The paper trains its estimator on sessions of waves at random frequencies and amplitudes;
a plan lists waves, or draws them (``random``, seeded: the same plan plays the same waves),
or both (the listed ones first). Every wave is checked against the rig's limits before the
first is played, so a plan never stops half-way on a wave it should not have held.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import yaml
from pydantic import Field, ValidationError, model_validator

from orchestrator.config.schema import ConfigModel, LimitsConfig
from orchestrator.config.yaml_errors import describe_errors, marks_of
from orchestrator.errors import UserInputError
from orchestrator.plain_text import PlainName

MAX_PLAN_BYTES = 1_000_000


class PlanWave(ConfigModel):
    frequency_hz: float = Field(gt=0, le=50)
    amplitude_deg: float = Field(gt=0, le=90)
    offset_deg: float = Field(default=0.0, ge=-90, le=90)
    cycles: int = Field(default=8, ge=1, le=100_000)


class RandomWaves(ConfigModel):
    """``count`` waves, frequency and amplitude uniform in their ranges (seeded); each
    ``cycles`` long, or more cycles where that would last less than ``min_seconds``."""

    count: int = Field(ge=1, le=10_000)
    frequency_hz: list[float] = Field(min_length=2, max_length=2)  # [LOW, HIGH]
    amplitude_deg: list[float] = Field(min_length=2, max_length=2)
    cycles: int = Field(default=8, ge=1, le=100_000)
    min_seconds: float = Field(default=0.0, ge=0, le=3600)
    seed: int = Field(default=0, ge=0, le=2**32 - 1)

    @model_validator(mode="after")
    def _ranges(self) -> RandomWaves:
        for name in ("frequency_hz", "amplitude_deg"):
            low, high = getattr(self, name)
            if not 0 < low <= high:
                raise ValueError(f"{name}: expected [LOW, HIGH] with 0 < LOW <= HIGH")
        return self


class RecordPlan(ConfigModel):
    name: PlainName = Field(min_length=1, max_length=200, pattern=r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$")
    material: PlainName = "other"
    sample_rate_hz: int = Field(default=1000, ge=1, le=100_000)
    # The sync LED lights at samples 0, N, 2N, ... of every wave (0: no sync, no video). Its
    # period should be no whole number of camera frames, so that the flashes fall at every
    # phase of a frame and pin the clock below one: 107 ms is 6.42 frames at 60 fps.
    sync_every: int = Field(default=107, ge=0, le=65_535)
    rest_s: float = Field(default=1.0, ge=0, le=3600)  # the servo parked between waves
    limits: LimitsConfig = LimitsConfig()
    waves: list[PlanWave] = Field(default_factory=list, max_length=10_000)
    random: RandomWaves | None = None

    @model_validator(mode="after")
    def _some_waves(self) -> RecordPlan:
        if not self.waves and self.random is None:
            raise ValueError("a plan needs waves: a list, or random: {count: ...}")
        # The labeller tells the waves' flash trains apart by the rests between them.
        if self.sync_every and self.rest_s * self.sample_rate_hz < 2 * (self.sync_every + 4):
            raise ValueError(
                f"rest_s {self.rest_s} is shorter than two sync periods ({self.sync_every} "
                f"samples at {self.sample_rate_hz} Hz): the video's waves could not be told apart"
            )
        return self

    def all_waves(self) -> list[PlanWave]:
        """The listed waves, then the drawn ones (the same draw for the same seed)."""
        drawn: list[PlanWave] = []
        if self.random is not None:
            r = self.random
            rng = np.random.default_rng(r.seed)
            for _ in range(r.count):
                f = round(float(rng.uniform(r.frequency_hz[0], r.frequency_hz[1])), 4)
                a = round(float(rng.uniform(r.amplitude_deg[0], r.amplitude_deg[1])), 3)
                cycles = max(r.cycles, math.ceil(r.min_seconds * f - 1e-9))
                drawn.append(PlanWave(frequency_hz=f, amplitude_deg=a, cycles=cycles))
        return [*self.waves, *drawn]


def load_plan(path: Path) -> RecordPlan:
    """Read and check PLAN.yaml: UserInputError naming the file, line and field."""
    shown = str(path)
    try:
        with path.open("rb") as stream:
            raw = stream.read(MAX_PLAN_BYTES + 1)
        if len(raw) > MAX_PLAN_BYTES:
            raise UserInputError(f"{shown}: more than 1 MB; a plan is a few kilobytes of YAML")
        text = raw.decode("utf-8")
        data = yaml.safe_load(text)
    except FileNotFoundError:
        raise UserInputError(f"{shown}: plan file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UserInputError(f"{shown}: cannot read the plan ({exc})") from None
    except yaml.YAMLError as exc:
        raise UserInputError(f"{shown}: not valid YAML ({exc})") from None
    if not isinstance(data, dict):
        raise UserInputError(f"{shown}: expected a mapping of plan fields (name:, waves: ...)")
    try:
        plan = RecordPlan.model_validate(data)
    except ValidationError as exc:
        raise UserInputError("\n".join(describe_errors(exc, marks_of(text), shown))) from None
    _check_limits(plan, shown, text)
    return plan


def _check_limits(plan: RecordPlan, shown: str, text: str) -> None:
    marks = marks_of(text)
    lim = plan.limits
    for index, wave in enumerate(plan.all_waves()):
        listed = index < len(plan.waves)
        line = marks.line_for(("waves", index) if listed else ("random",)) or 1
        where = f"{shown}:{line}: {'waves' if listed else 'random'} wave {index}"
        problem = _beyond_limits(wave, lim)
        if problem:
            raise UserInputError(f"{where}: {problem}")


def _beyond_limits(wave: PlanWave, lim: LimitsConfig) -> str | None:
    speed = 4 * wave.amplitude_deg * wave.frequency_hz  # the triangle's angular speed
    if wave.amplitude_deg > lim.max_amplitude_deg:
        return (
            f"amplitude {wave.amplitude_deg} deg > limits.max_amplitude_deg {lim.max_amplitude_deg}"
        )
    if wave.frequency_hz > lim.max_frequency_hz:
        return f"frequency {wave.frequency_hz} Hz > limits.max_frequency_hz {lim.max_frequency_hz}"
    if speed > lim.max_speed_deg_s:
        return f"speed 4*A*f = {speed:g} deg/s > limits.max_speed_deg_s {lim.max_speed_deg_s}"
    if not lim.min_offset_deg <= wave.offset_deg <= lim.max_offset_deg:
        bounds = f"[{lim.min_offset_deg}, {lim.max_offset_deg}]"
        return f"offset {wave.offset_deg} deg outside limits.min/max_offset_deg {bounds}"
    return None
