"""The campaign file: pydantic models, YAML loading with file:line: field-path errors, hashing.

A campaign file is the whole description of an experiment. It is validated completely before
anything is touched (no database, no port), and every error names the file, the line and the
dotted field path, says what was expected and what was found, and suggests the nearest known
key for a misspelt one. Units at this edge are the user's (mm, deg, Hz); ``CampaignConfig``
offers SI views (``length_m``, ``frequency_bounds_hz``) so the code inside stays in SI.

``config_hash`` fingerprints the validated model (canonical JSON, sha256) so a resume can tell
whether the file changed; ``compare_configs`` says whether a change is an allowed extension
(budget, time-outs, port) or one that would change the meaning of earlier trials.
"""

from __future__ import annotations

import datetime as dt
import difflib
import hashlib
import json
import math
import types
import typing
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, ValidationError, field_validator
from pydantic.fields import FieldInfo

from orchestrator import yaml_bounds
from orchestrator.alerts import AlertsConfig
from orchestrator.errors import UserInputError

# The natural bending frequency in air the paper measured for each material (Hz).
DEFAULT_F0_HZ: dict[str, float] = {"dragonskin": 3.2, "ecoflex": 2.7}
# Where shipped estimator checkpoints live: a bare name like `dragonskin-affine` resolves here.
FROZEN_DIR = Path(__file__).resolve().parent.parent / "estimators" / "frozen"
CHECKPOINT_SUFFIX = ".safetensors"
# A campaign file is a few kB; a long grid some tens. Beyond this it is not a campaign file.
MAX_CAMPAIGN_BYTES = 1_000_000

Number = Annotated[float, Field(allow_inf_nan=False)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, strict=True)


# ---------------------------------------------------------------------------- tentacle


class TentacleConfig(_Model):
    material: Literal["dragonskin", "ecoflex", "other"]
    length_mm: float = Field(220.0, gt=0, le=5000)
    root_diameter_mm: float = Field(24.0, gt=0, le=500)
    # Natural bending frequency in air; defaults to the paper's value for the material.
    f0_hz: float | None = Field(None, gt=0, le=100)

    @property
    def length_m(self) -> float:
        return self.length_mm / 1000.0

    @property
    def resolved_f0_hz(self) -> float:
        if self.f0_hz is not None:
            return self.f0_hz
        return DEFAULT_F0_HZ[self.material]


# ---------------------------------------------------------------------------- rig


class PressureCalibrationConfig(_Model):
    supply_v: float | None = Field(None, gt=0)
    vref_v: float | None = Field(None, gt=0)
    adc_bits: int | None = Field(None, ge=8, le=32)
    sensitivity_per_kpa: float | None = Field(None, gt=0)
    offset_fraction: float | None = None


class LoadCalibrationConfig(_Model):
    counts_per_newton: float | None = Field(None, gt=0)
    offset_counts: float | None = None


class ServoCalibrationConfig(_Model):
    counts_per_rev: int | None = Field(None, ge=16)
    center_counts: int | None = Field(None, ge=0)


class CalibrationConfig(_Model):
    """Overrides of drivers.calibration's defaults; a field left out keeps the default."""

    pressure: PressureCalibrationConfig = PressureCalibrationConfig()
    load: LoadCalibrationConfig = LoadCalibrationConfig()
    servo: ServoCalibrationConfig = ServoCalibrationConfig()

    def to_rig_calibration(self) -> Any:
        """The drivers' ``RigCalibration`` with these overrides applied."""
        from dataclasses import replace

        from drivers.calibration import RigCalibration

        base = RigCalibration()

        def _set(obj: Any, part: _Model) -> Any:
            changes = {k: v for k, v in part.model_dump().items() if v is not None}
            return replace(obj, **changes)

        return RigCalibration(
            pressure=_set(base.pressure, self.pressure),
            load=_set(base.load, self.load),
            servo=_set(base.servo, self.servo),
        )


class LimitsConfig(_Model):
    """Safety limits of the rig; no proposal may leave them."""

    max_amplitude_deg: float = Field(40.0, gt=0, le=90)
    max_frequency_hz: float = Field(8.0, gt=0, le=50)
    # The triangle's angular speed is 4*A*f; the paper's servo could not follow 30 deg past 5 Hz.
    max_speed_deg_s: float = Field(720.0, gt=0, le=20000)
    min_offset_deg: float = Field(-45.0, ge=-90, le=90)
    max_offset_deg: float = Field(45.0, ge=-90, le=90)


class TimeoutsConfig(_Model):
    connect_s: float = Field(5.0, gt=0, le=600)
    read_s: float = Field(0.5, gt=0, le=60)  # a read that returns short after this is a stall
    trial_slack_s: float = Field(10.0, ge=0, le=3600)  # allowed beyond the wave's own duration
    reconnect_attempts: int = Field(5, ge=0, le=1000)
    reconnect_backoff_s: float = Field(1.0, ge=0, le=600)


class RecordingRuleConfig(_Model):
    """What a recording may lose and still be scored (docs/protocol.md, "What counts as a
    valid recording", has the measurement behind the defaults)."""

    max_dropped_fraction: float = Field(0.10, ge=0, lt=1)  # of the samples the wave played
    max_gap_s: float = Field(0.02, ge=0, le=10)  # the longest run of lost samples


class RigConfig(_Model):
    port: str = Field(min_length=1)  # `sim://dragonskin?seed=1`, `/dev/ttyACM0`, `COM3`
    baud: int = Field(1_000_000, gt=0)  # 16 MHz / 16 exactly: docs/firmware.md
    sample_rate_hz: float = Field(1000.0, gt=0, le=100_000)
    calibration: CalibrationConfig = CalibrationConfig()
    limits: LimitsConfig = LimitsConfig()
    timeouts: TimeoutsConfig = TimeoutsConfig()
    recording: RecordingRuleConfig = RecordingRuleConfig()

    @field_validator("port")
    @classmethod
    def _sim_port_opens(cls, value: str) -> str:
        # The sim port's own parser: a URL passing here is one the simulated port opens.
        if value.startswith("sim://"):
            from drivers.sim.protocol_sim import parse_sim_url

            parse_sim_url(value)
        return value

    @field_validator("sample_rate_hz")
    @classmethod
    def _whole_hz(cls, value: float) -> float:
        # The rig streams a whole number of samples per second (the wire carries an integer).
        if value < 1 or not float(value).is_integer():
            raise ValueError(f"expected a whole number of samples per second (>= 1), got {value}")
        return value

    @property
    def simulated(self) -> bool:
        return self.port.startswith("sim://")


# ---------------------------------------------------------------------------- search space


# How people write the frequency ratio; the file's spelling is `unit: ratio`.
_RATIO_SPELLINGS = ("f/f0", "f/f_0", "f/fo", "ratio(f/f0)", "f_over_f0", "fratio")


class FrequencyAxis(_Model):
    """A continuous range (``min``/``max``) or a set of ``values``, in Hz or as f/f0."""

    min: float | None = Field(None, gt=0)
    max: float | None = Field(None, gt=0)
    values: list[Annotated[float, Field(gt=0)]] | None = Field(None, min_length=1)
    unit: Literal["hz", "ratio"] = "hz"

    @field_validator("unit", mode="before")
    @classmethod
    def _unit_spelling(cls, value: Any) -> Any:
        # Units are written many ways by hand: Hz, HZ, hz all mean hertz.
        if not isinstance(value, str):
            return value
        spelt = value.strip().lower()
        if spelt.replace(" ", "") in _RATIO_SPELLINGS:
            raise ValueError(
                f"expected 'hz' or 'ratio', got {value!r}; did you mean 'ratio' (f/f0)?"
            )
        return spelt

    def _check(self) -> list[tuple[tuple[str, ...], str]]:
        return _axis_errors(self.min, self.max, self.values)


class AmplitudeAxis(_Model):
    """A continuous range (``min``/``max``) or a set of ``values``, in degrees."""

    min: float | None = Field(None, ge=0)
    max: float | None = Field(None, gt=0)
    values: list[Annotated[float, Field(gt=0)]] | None = Field(None, min_length=1)

    def _check(self) -> list[tuple[tuple[str, ...], str]]:
        return _axis_errors(self.min, self.max, self.values)


def _axis_errors(
    lo: float | None, hi: float | None, values: list[float] | None
) -> list[tuple[tuple[str, ...], str]]:
    if values is not None:
        if lo is not None or hi is not None:
            return [(("values",), "give either min/max or values, not both")]
        if len(set(values)) != len(values):
            return [(("values",), f"values must be distinct, got {values}")]
        return []
    if lo is None or hi is None:
        missing = "min" if lo is None else "max"
        return [((missing,), "a range needs both min and max (or give values instead)")]
    if not lo < hi:
        return [(("max",), f"expected max > min, got min={lo} and max={hi}")]
    return []


class RangeConfig(_Model):
    min: float | None = None
    max: float | None = None


class AbandonedRegion(_Model):
    """A region never to propose (it harms the tentacle). An axis left out spans everything.

    Frequencies are in the search space's frequency unit; a single setting is min == max.
    """

    frequency: RangeConfig = RangeConfig()
    amplitude_deg: RangeConfig = RangeConfig()
    reason: str = ""


class SearchSpaceConfig(_Model):
    frequency: FrequencyAxis
    amplitude_deg: AmplitudeAxis
    abandoned: list[AbandonedRegion] = []


# ---------------------------------------------------------------------------- objective etc.


class ObjectiveConfig(_Model):
    metric: Literal["twi", "tip_deflection", "thrust"] = "twi"
    direction: Literal["maximize", "minimize"] = "maximize"


class TwiConfig(_Model):
    """Which field of the estimated shape the TWI decomposes, and in which frame.

    The defaults are the project's definition (``estimators.metrics.DEFAULT_FIELD`` and
    ``DEFAULT_FRAME``, settled in docs/twin-calibration.md; a test keeps them equal); a lab
    whose paper used another can name it here.
    """

    field: Literal["displacement", "angle", "curvature"] = "angle"
    frame: Literal["lab", "root"] = "lab"


class GridPoint(_Model):
    frequency: float = Field(gt=0)  # in the search space's frequency unit
    amplitude_deg: float = Field(gt=0)


class SweepConfig(_Model):
    """A regular sweep: frequencies from start to stop in steps, at each listed amplitude."""

    frequency_start: float = Field(gt=0)
    frequency_stop: float = Field(gt=0)
    frequency_step: float = Field(gt=0)
    amplitude_deg: list[Annotated[float, Field(gt=0)]] = Field(min_length=1)

    def points(self) -> list[tuple[float, float]]:
        n = math.floor((self.frequency_stop - self.frequency_start) / self.frequency_step + 1e-9)
        freqs = [round(self.frequency_start + i * self.frequency_step, 12) for i in range(n + 1)]
        return [(f, a) for a in self.amplitude_deg for f in freqs]


class OptimiserConfig(_Model):
    acquisition: Literal["ei_plus", "ei_per_second_plus", "log_ei", "ucb", "random", "grid"] = (
        "ei_plus"
    )
    exploration_ratio: float = Field(0.8, ge=0, le=10)
    initial_design: int = Field(4, ge=1, le=1000)
    seed: int = Field(0, ge=0, le=2**32 - 1)
    ucb_beta: float = Field(2.0, gt=0, le=100)
    grid: list[GridPoint] | None = Field(None, min_length=1)
    sweep: SweepConfig | None = None

    def grid_points(self) -> list[tuple[float, float]]:
        """(frequency in the space's unit, amplitude_deg) for acquisition ``grid``, in order."""
        if self.grid is not None:
            return [(p.frequency, p.amplitude_deg) for p in self.grid]
        if self.sweep is not None:
            return self.sweep.points()
        return []


class ProtocolConfig(_Model):
    tare: bool = True
    settle_s: float = Field(2.0, ge=0, le=3600)
    warmup_cycles: int = Field(2, ge=0, le=10_000)
    measured_cycles: int = Field(10, ge=1, le=100_000)
    rest_s: float = Field(5.0, ge=0, le=3600)
    offset_deg: float = Field(0.0, ge=-90, le=90)


class EstimatorConfig(_Model):
    # A path relative to the campaign file, or a shipped name resolving to estimators/frozen/.
    checkpoint: str = Field("dragonskin-affine", min_length=1)


class BudgetConfig(_Model):
    max_trials: int | None = Field(30, ge=1, le=1_000_000)
    max_hours: float | None = Field(None, gt=0, le=24 * 365)
    # A clock time ("07:30", the next one after the campaign starts) or an ISO date-time.
    stop_at: str | None = None
    # How many trials may run at once on the campaign's workers (docs/multi-rig.md).
    max_concurrent: int = Field(1, ge=1, le=1000)

    @field_validator("stop_at", mode="before")
    @classmethod
    def _stop_at_text(cls, value: Any) -> Any:
        if isinstance(value, bool):
            raise ValueError(f"expected a clock time like '07:30' or an ISO date-time, got {value}")
        if isinstance(value, int):
            # YAML 1.1 reads an unquoted 7:30 as the base-60 number 450.
            raise ValueError(
                f"expected a clock time in quotes like '07:30', got the number {value} "
                "(YAML reads an unquoted h:mm as a number)"
            )
        if isinstance(value, dt.datetime):
            return value.isoformat()
        if isinstance(value, dt.date):
            return dt.datetime.combine(value, dt.time()).isoformat()
        return value

    @field_validator("stop_at")
    @classmethod
    def _stop_at_parses(cls, value: str | None) -> str | None:
        if value is not None:
            _parse_stop_at(value)
        return value

    def stop_at_datetime(self, started: dt.datetime) -> dt.datetime | None:
        """The instant to stop by, for a campaign started at ``started`` (same tz-awareness).

        A date-time with an offset ("2030-01-01T00:00+05:00") is that instant; one without
        is the computer's local time, like a clock time. The result is naive local time when
        ``started`` is naive (the runner's clock), so the two always compare.
        """
        if self.stop_at is None:
            return None
        parsed = _parse_stop_at(self.stop_at)
        if isinstance(parsed, dt.datetime):
            if started.tzinfo is None:
                # An aware instant in local wall time; a naive one is local time already.
                return parsed.astimezone().replace(tzinfo=None) if parsed.tzinfo else parsed
            # A naive time is local: astimezone() reads a naive datetime as local time.
            return parsed.astimezone(started.tzinfo)
        candidate = started.replace(
            hour=parsed.hour, minute=parsed.minute, second=parsed.second, microsecond=0
        )
        if candidate <= started:
            candidate += dt.timedelta(days=1)
        return candidate


def _parse_stop_at(text: str) -> dt.time | dt.datetime:
    for fmt in ("%H:%M", "%H:%M:%S"):
        try:
            return dt.datetime.strptime(text, fmt).time()
        except ValueError:
            pass
    try:
        return dt.datetime.fromisoformat(text)
    except ValueError:
        raise ValueError(
            f"expected a clock time like '07:30' or an ISO date-time like "
            f"'2026-12-13T07:30', got {text!r}"
        ) from None


class FailureBudgetConfig(_Model):
    max_consecutive: int = Field(3, ge=1, le=100_000)
    max_total: int = Field(10, ge=1, le=1_000_000)
    retries: int = Field(1, ge=0, le=100)  # re-runs of a failed setting before moving on


class CampaignConfig(_Model):
    name: str = Field(min_length=1, max_length=200, pattern=r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$")
    tentacle: TentacleConfig
    rig: RigConfig
    search_space: SearchSpaceConfig
    objective: ObjectiveConfig = ObjectiveConfig()
    twi: TwiConfig = TwiConfig()
    optimiser: OptimiserConfig = OptimiserConfig()
    protocol: ProtocolConfig = ProtocolConfig()
    estimator: EstimatorConfig = EstimatorConfig()
    budget: BudgetConfig = BudgetConfig()
    failure_budget: FailureBudgetConfig = FailureBudgetConfig()
    database: str = "sqlite:///results.db"
    # Who to tell when the campaign ends or stalls (docs/dashboard.md). Excluded from the
    # dump, so from the config hash: alerts change nothing a trial means.
    alerts: AlertsConfig | None = Field(None, exclude=True)

    # Where the file was read from (not part of the hash: moving a file changes no meaning).
    _source: Path | None = PrivateAttr(default=None)

    @field_validator("database")
    @classmethod
    def _database_url(cls, value: str) -> str:
        from sqlalchemy.engine import make_url
        from sqlalchemy.exc import ArgumentError

        try:
            make_url(value)
        except ArgumentError:
            raise ValueError(
                f"expected an SQLAlchemy URL like 'sqlite:///results.db', got {value!r}"
            ) from None
        from orchestrator.database_url import in_memory_reason

        memory = in_memory_reason(value)
        if memory is not None:
            raise ValueError(memory)
        return value

    @property
    def source(self) -> Path | None:
        return self._source

    @property
    def f0_hz(self) -> float:
        return self.tentacle.resolved_f0_hz

    @property
    def length_m(self) -> float:
        return self.tentacle.length_m

    def frequency_to_hz(self, value: float) -> float:
        """A frequency in the search space's unit, in Hz."""
        return value * self.f0_hz if self.search_space.frequency.unit == "ratio" else value

    @property
    def frequency_bounds_hz(self) -> tuple[float, float]:
        axis = self.search_space.frequency
        vals = axis.values if axis.values is not None else [axis.min, axis.max]
        hz = [self.frequency_to_hz(float(v)) for v in vals if v is not None]
        return min(hz), max(hz)

    @property
    def amplitude_bounds_deg(self) -> tuple[float, float]:
        axis = self.search_space.amplitude_deg
        vals = axis.values if axis.values is not None else [axis.min, axis.max]
        return min(v for v in vals if v is not None), max(v for v in vals if v is not None)

    def speed_limit_removes(self) -> float:
        """Fraction of the search space above the servo speed limit (see space_coverage)."""
        from orchestrator.space_coverage import Axis, speed_limit_removed_fraction

        fa, aa = self.search_space.frequency, self.search_space.amplitude_deg
        f_values = None if fa.values is None else [self.frequency_to_hz(v) for v in fa.values]
        return speed_limit_removed_fraction(
            Axis.of(*self.frequency_bounds_hz, f_values),
            Axis.of(*self.amplitude_bounds_deg, aa.values),
            self.rig.limits.max_speed_deg_s,
        )

    def is_abandoned(self, frequency_hz: float, amplitude_deg: float) -> bool:
        """Whether a setting lies in one of the campaign's abandoned regions."""
        for region in self.search_space.abandoned:
            f_lo, f_hi = region.frequency.min, region.frequency.max
            a_lo, a_hi = region.amplitude_deg.min, region.amplitude_deg.max
            tol = 1e-9
            if f_lo is not None and frequency_hz < self.frequency_to_hz(f_lo) - tol:
                continue
            if f_hi is not None and frequency_hz > self.frequency_to_hz(f_hi) + tol:
                continue
            if a_lo is not None and amplitude_deg < a_lo - tol:
                continue
            if a_hi is not None and amplitude_deg > a_hi + tol:
                continue
            return True
        return False

    def estimator_checkpoint_path(self) -> Path:
        """The checkpoint file: a shipped name, or a path relative to the campaign file."""
        return resolve_checkpoint(self.estimator.checkpoint, self._source)


def resolve_checkpoint(checkpoint: str, campaign_file: Path | None) -> Path:
    """A bare name (no folder, no suffix) is a shipped checkpoint in estimators/frozen/."""
    if "/" not in checkpoint and "\\" not in checkpoint and "." not in checkpoint:
        return FROZEN_DIR / f"{checkpoint}{CHECKPOINT_SUFFIX}"
    path = Path(checkpoint).expanduser()
    if not path.is_absolute() and campaign_file is not None:
        path = campaign_file.resolve().parent / path
    return path


# ---------------------------------------------------------------------------- loading


class _Marks:
    """Line numbers (1-based) of every key and value in a YAML document, by field path."""

    def __init__(self) -> None:
        self.key_line: dict[tuple[str | int, ...], int] = {}
        self.value_line: dict[tuple[str | int, ...], int] = {}

    def line_for(self, path: Sequence[str | int]) -> int | None:
        p = tuple(path)
        while True:
            if p in self.key_line:
                return self.key_line[p]
            if p in self.value_line:
                return self.value_line[p]
            if not p:
                return None
            p = p[:-1]


def _walk(node: yaml.Node, path: tuple[str | int, ...], marks: _Marks) -> Iterator[tuple[int, str]]:
    """Record line marks; yield (line, message) for every duplicate key."""
    marks.value_line.setdefault(path, node.start_mark.line + 1)
    if isinstance(node, yaml.MappingNode):
        seen: dict[str, int] = {}
        for key_node, value_node in node.value:
            key = key_node.value if isinstance(key_node, yaml.ScalarNode) else str(key_node)
            line = key_node.start_mark.line + 1
            if key in seen:
                dotted = _dotted((*path, key))
                yield line, f"{dotted}: duplicate key (first given on line {seen[key]})"
                continue
            seen[key] = line
            marks.key_line[(*path, key)] = line
            yield from _walk(value_node, (*path, key), marks)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            yield from _walk(item, (*path, i), marks)


def _dotted(path: Sequence[str | int]) -> str:
    out = ""
    for part in path:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out or "(top level)"


def load_campaign(path: str | Path, *, check_files: bool = True) -> CampaignConfig:
    """Read and validate a campaign file. Raises UserInputError listing every problem found.

    With ``check_files`` the estimator checkpoint must exist. Nothing is written or opened
    besides the file itself.
    """
    file = Path(path)
    shown = str(path)
    try:
        with file.open("rb") as stream:  # bounded: /dev/zero or a huge file is not a campaign
            raw = stream.read(MAX_CAMPAIGN_BYTES + 1)
        if len(raw) > MAX_CAMPAIGN_BYTES:
            raise UserInputError(
                f"{shown}: more than {MAX_CAMPAIGN_BYTES // 1_000_000} MB; a campaign file is "
                "a few kilobytes of YAML"
            )
        text = raw.decode("utf-8")
    except FileNotFoundError:
        raise UserInputError(f"{shown}: campaign file not found") from None
    except IsADirectoryError:
        raise UserInputError(f"{shown}: is a folder, expected a campaign YAML file") from None
    except UnicodeDecodeError:
        raise UserInputError(f"{shown}: not a text file (expected UTF-8 YAML)") from None
    except OSError as exc:
        raise UserInputError(f"{shown}: cannot read the file ({exc.strerror})") from None
    config = parse_campaign(text, shown)
    config._source = file
    if check_files:
        ckpt = config.estimator_checkpoint_path()
        if not ckpt.is_file():
            marks = _marks_of(text)
            given = ("estimator", "checkpoint") in marks.key_line
            line = marks.line_for(("estimator", "checkpoint")) or 1
            default = "" if given else f" (not given: the default {config.estimator.checkpoint!r})"
            raise UserInputError(
                f"{shown}:{line}: estimator.checkpoint{default}: no checkpoint file at {ckpt}"
            )
    return config


def _marks_of(text: str) -> _Marks:
    marks = _Marks()
    node = yaml_bounds.compose(text)
    if node is not None:
        for _ in _walk(node, (), marks):
            pass
    return marks


def parse_campaign(text: str, where: str = "<campaign>") -> CampaignConfig:
    """Validate campaign YAML text; ``where`` names it in messages (normally the file path).

    No file is checked (a checkpoint path is relative to a file this text may not have).
    """
    try:
        node = yaml_bounds.compose(text)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark is not None else 1
        problem = exc.problem or exc.context or "malformed YAML"
        raise UserInputError(f"{where}:{line}: not valid YAML: {problem}") from None
    except yaml.YAMLError as exc:
        raise UserInputError(f"{where}: not valid YAML: {exc}") from None
    if node is None:
        raise UserInputError(f"{where}:1: the file is empty, expected a campaign mapping")
    if not isinstance(node, yaml.MappingNode):
        raise UserInputError(
            f"{where}:{node.start_mark.line + 1}: expected a mapping of campaign fields "
            f"(name:, tentacle:, rig:, ...) at the top level"
        )
    marks = _Marks()
    problems = [f"{where}:{line}: {msg}" for line, msg in _walk(node, (), marks)]
    if problems:
        raise UserInputError(_join(problems))
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:  # e.g. a tag safe_load cannot construct
        raise UserInputError(f"{where}: not valid YAML: {exc}") from None
    try:
        config = CampaignConfig.model_validate(data)
    except ValidationError as exc:
        raise UserInputError(_join(_describe_errors(exc, marks, where))) from None
    cross = _cross_checks(config)
    if cross:
        raise UserInputError(
            _join(
                f"{where}:{marks.line_for(path) or 1}: {_dotted(path)}: {msg}"
                for path, msg in cross
            )
        )
    return config


def _join(lines: typing.Iterable[str]) -> str:
    items = list(lines)
    return items[0] if len(items) == 1 else "\n".join(items)


def _cross_checks(config: CampaignConfig) -> list[tuple[tuple[str | int, ...], str]]:
    """Rules that tie several fields together (range forms, limits, grid settings)."""
    errors: list[tuple[tuple[str | int, ...], str]] = []
    ss = config.search_space
    for name, axis in (("frequency", ss.frequency), ("amplitude_deg", ss.amplitude_deg)):
        errors += [(("search_space", name, *p), m) for p, m in axis._check()]
    if errors:
        return errors
    limits = config.rig.limits
    f_lo, f_hi = config.frequency_bounds_hz
    if f_hi > limits.max_frequency_hz:
        key = "values" if ss.frequency.values is not None else "max"
        errors.append(
            (
                ("search_space", "frequency", key),
                f"reaches {f_hi:g} Hz, above rig.limits.max_frequency_hz = "
                f"{limits.max_frequency_hz:g} Hz",
            )
        )
    a_lo, a_hi = config.amplitude_bounds_deg
    if a_hi > limits.max_amplitude_deg:
        key = "values" if ss.amplitude_deg.values is not None else "max"
        errors.append(
            (
                ("search_space", "amplitude_deg", key),
                f"reaches {a_hi:g} deg, above rig.limits.max_amplitude_deg = "
                f"{limits.max_amplitude_deg:g} deg",
            )
        )
    # The slowest, smallest corner must be playable, or nothing in the space is.
    if 4.0 * a_lo * f_lo > limits.max_speed_deg_s:
        errors.append(
            (
                ("search_space",),
                f"even the slowest setting ({f_lo:g} Hz, {a_lo:g} deg) needs "
                f"{4 * a_lo * f_lo:g} deg/s, above rig.limits.max_speed_deg_s",
            )
        )
    elif config.speed_limit_removes() >= 1.0 - 1e-12:
        # Only the corner itself is on the limit: a space of zero area.
        errors.append(
            (
                ("rig", "limits", "max_speed_deg_s"),
                f"{limits.max_speed_deg_s:g} deg/s leaves none of the search space: only "
                f"the slowest corner ({f_lo:g} Hz, {a_lo:g} deg) is at the limit",
            )
        )
    for i, region in enumerate(ss.abandoned):
        for axis in ("frequency", "amplitude_deg"):
            bounds = getattr(region, axis)
            if bounds.min is not None and bounds.max is not None and bounds.min > bounds.max:
                errors.append(
                    (
                        ("search_space", "abandoned", i, axis, "max"),
                        f"expected max >= min, got min={bounds.min:g} and max={bounds.max:g}",
                    )
                )
    if config.rig.simulated:
        from drivers.sim.firmware import MAX_RATE_HZ

        if config.rig.sample_rate_hz > MAX_RATE_HZ:
            errors.append(
                (
                    ("rig", "sample_rate_hz"),
                    f"{config.rig.sample_rate_hz:g} Hz is above the simulated rig's maximum "
                    f"of {MAX_RATE_HZ} Hz",
                )
            )
    if limits.min_offset_deg > limits.max_offset_deg:
        errors.append((("rig", "limits", "max_offset_deg"), "expected max_offset_deg >= min"))
    off = config.protocol.offset_deg
    if not limits.min_offset_deg <= off <= limits.max_offset_deg:
        errors.append(
            (
                ("protocol", "offset_deg"),
                f"{off:g} deg lies outside rig.limits offset range "
                f"[{limits.min_offset_deg:g}, {limits.max_offset_deg:g}] deg",
            )
        )
    if off + a_hi > 90 or off - a_hi < -90:
        errors.append((("protocol", "offset_deg"), "offset plus amplitude exceeds +-90 deg"))
    if config.tentacle.material == "other" and config.tentacle.f0_hz is None:
        errors.append((("tentacle", "f0_hz"), "required when material is 'other'"))
    opt = config.optimiser
    if opt.acquisition == "grid":
        if opt.grid is None and opt.sweep is None:
            errors.append(
                (("optimiser", "acquisition"), "acquisition 'grid' needs optimiser.grid or .sweep")
            )
        if opt.grid is not None and opt.sweep is not None:
            errors.append((("optimiser", "sweep"), "give either grid or sweep, not both"))
    elif opt.grid is not None or opt.sweep is not None:
        key = "grid" if opt.grid is not None else "sweep"
        errors.append(
            (("optimiser", key), f"only used with acquisition 'grid', not {opt.acquisition!r}")
        )
    for i, (f, a) in enumerate(opt.grid_points()):
        f_hz = config.frequency_to_hz(f)
        if f_hz > limits.max_frequency_hz or a > limits.max_amplitude_deg:
            where = ("optimiser", "grid", i) if opt.grid is not None else ("optimiser", "sweep")
            errors.append((where, f"setting ({f_hz:g} Hz, {a:g} deg) is outside rig.limits"))
            break
    if opt.sweep is not None and opt.sweep.frequency_stop < opt.sweep.frequency_start:
        errors.append((("optimiser", "sweep", "frequency_stop"), "expected stop >= start"))
    b = config.budget
    if b.max_trials is None and b.max_hours is None and b.stop_at is None:
        errors.append((("budget",), "give at least one of max_trials, max_hours, stop_at"))
    return errors


def _describe_errors(exc: ValidationError, marks: _Marks, where: str) -> list[str]:
    out: list[tuple[int, str]] = []
    for err in exc.errors(include_url=False):
        loc = tuple(p for p in err["loc"] if isinstance(p, str | int))
        line = marks.line_for(loc) or 1
        out.append((line, f"{where}:{line}: {_dotted(loc)}: {_explain(err, loc)}"))
    return [text for _, text in sorted(out, key=lambda item: item[0])]


def _explain(err: Mapping[str, Any], loc: tuple[str | int, ...]) -> str:
    kind = err["type"]
    got = err.get("input")
    if kind == "extra_forbidden":
        known = _known_keys(loc[:-1])
        hint = difflib.get_close_matches(str(loc[-1]), known, n=1, cutoff=0.5)
        suggestion = f"; did you mean {hint[0]!r}?" if hint else ""
        return f"unknown key{suggestion} (known keys: {', '.join(known)})"
    if kind == "missing":
        return "required field is missing"
    if kind == "literal_error":
        allowed = _field_literals(loc)
        hint = difflib.get_close_matches(str(got), allowed, n=1, cutoff=0.5) if allowed else []
        suggestion = f"; did you mean {hint[0]!r}?" if hint else ""
        return f"expected one of {', '.join(map(repr, allowed))}, got {got!r}{suggestion}"
    if kind == "value_error":
        return str(err["ctx"]["error"]) if "ctx" in err else err["msg"]
    expected = _expected(loc)
    if kind in {"model_type", "model_attributes_type", "dict_type"}:
        return f"expected a mapping of fields, got {_show(got)}"
    if kind == "list_type":
        return f"expected a list, got {_show(got)}"
    if kind == "string_pattern_mismatch" and loc == ("name",):
        return (
            f"expected letters, digits, '_', '-' or '.' (starting with a letter or digit), "
            f"got {_show(got)}"
        )
    if kind == "string_too_long":
        # The name goes into file names (tentacle-NAME.log) and onto every screen line.
        why = " (it becomes part of file names, which are limited to 255 bytes)"
        return (
            f"expected at most {err['ctx']['max_length']} characters"
            f"{why if loc == ('name',) else ''}, got {len(got)} characters"
        )
    if expected:
        return f"expected {expected}, got {_show(got)}"
    return f"{err['msg']}, got {_show(got)}"


def _show(value: Any) -> str:
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, str) and len(value) > 60:  # a message quotes, it does not reprint
        return f"{value[:40]!r}... ({len(value)} characters)"
    return repr(value)


def _field_at(loc: Sequence[str | int]) -> FieldInfo | None:
    """The pydantic FieldInfo for a path into CampaignConfig (list indices skipped)."""
    model: Any = CampaignConfig
    info: FieldInfo | None = None
    for part in loc:
        if isinstance(part, int):
            continue
        fields = getattr(model, "model_fields", None)
        if not fields or part not in fields:
            return None
        info = fields[part]
        model = _model_in(info.annotation)
    return info


def _model_in(annotation: Any) -> Any:
    """The BaseModel class inside an annotation like ``X | None`` or ``list[X]``."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in typing.get_args(annotation):
        found = _model_in(arg)
        if found is not None:
            return found
    return None


def _known_keys(loc: Sequence[str | int]) -> list[str]:
    model: Any = CampaignConfig if not loc else None
    if loc:
        info = _field_at(loc)
        model = _model_in(info.annotation) if info is not None else None
    return list(model.model_fields) if model is not None else []


def _field_literals(loc: Sequence[str | int]) -> list[str]:
    info = _field_at(loc)
    if info is None:
        return []
    out: list[str] = []
    stack = [info.annotation]
    while stack:
        ann = stack.pop()
        if typing.get_origin(ann) is Literal:
            out += [str(a) for a in typing.get_args(ann)]
        else:
            stack += list(typing.get_args(ann))
    return out


def _non_none(annotation: Any) -> Any:
    """``X`` from ``X | None`` (the annotation itself otherwise)."""
    args = [a for a in typing.get_args(annotation) if a is not type(None)]
    if typing.get_origin(annotation) in (typing.Union, types.UnionType) and len(args) == 1:
        return args[0]
    return annotation


def _split_annotated(annotation: Any) -> tuple[Any, list[Any]]:
    """(base type, constraint metadata) of ``Annotated[T, Field(...)]`` or a plain ``T``."""
    if typing.get_origin(annotation) is not Annotated:
        return annotation, []
    base, *extra = typing.get_args(annotation)
    meta: list[Any] = []
    for item in extra:
        meta += list(item.metadata) if isinstance(item, FieldInfo) else [item]
    return base, meta


def _expected(loc: Sequence[str | int]) -> str:
    """'a number between 0 and 10' etc., from the field's type and bounds."""
    info = _field_at(loc)
    if info is None:
        return ""
    kind = _non_none(info.annotation)
    meta = list(info.metadata)
    if isinstance(loc[-1], int):  # an item of a list field
        if typing.get_origin(kind) is not list:
            return ""
        kind, meta = _split_annotated(typing.get_args(kind)[0])
    lo = hi = None
    strict_lo = strict_hi = False
    min_length = None
    for m in meta:
        lo, strict_lo = _bound(m, lo, strict_lo)
        hi, strict_hi = _upper(m, hi, strict_hi)
        min_length = getattr(m, "min_length", None) or min_length
    if kind is bool:
        return "true or false"
    if kind is str:
        return "non-empty text" if min_length else "text"
    if kind is int:
        noun = "an integer"
    elif kind is float:
        noun = "a number"
    else:
        return ""
    low = None if lo is None else f"{'>' if strict_lo else '>='} {_num(lo)}"
    high = None if hi is None else f"{'<' if strict_hi else '<='} {_num(hi)}"
    if lo is not None and hi is not None:
        if not strict_lo and not strict_hi:
            return f"{noun} between {_num(lo)} and {_num(hi)}"
        return f"{noun} {low} and {high}"
    return " ".join(p for p in (noun, low or high) if p)


def _num(value: float) -> str:
    return str(int(value)) if float(value).is_integer() else f"{value:g}"


def _bound(m: Any, lo: float | None, strict: bool) -> tuple[float | None, bool]:
    if getattr(m, "gt", None) is not None:
        return float(m.gt), True
    if getattr(m, "ge", None) is not None:
        return float(m.ge), False
    return lo, strict


def _upper(m: Any, hi: float | None, strict: bool) -> tuple[float | None, bool]:
    if getattr(m, "lt", None) is not None:
        return float(m.lt), True
    if getattr(m, "le", None) is not None:
        return float(m.le), False
    return hi, strict


# ---------------------------------------------------------------------------- hashing, diff


def canonical_json(config: CampaignConfig) -> str:
    """The validated model as canonical JSON: sorted keys, defaults filled in, no spaces."""
    return json.dumps(config.model_dump(mode="json"), sort_keys=True, separators=(",", ":"))


def config_hash(config: CampaignConfig) -> str:
    """sha256 of the canonical JSON: equal for files that mean the same campaign."""
    return hashlib.sha256(canonical_json(config).encode("utf-8")).hexdigest()


# Field paths a resume may change (prefix match): they extend or operate the campaign without
# changing what an earlier trial means. Everything else is meaning-changing.
EXTENSION_PATHS: tuple[str, ...] = (
    "budget",
    "failure_budget",
    "rig.port",
    "rig.baud",
    "rig.timeouts",
    "rig.recording",
    "rig.limits",
    "protocol.rest_s",
    "database",
)


@dataclass(frozen=True)
class ConfigDiff:
    """What changed between the stored campaign and the file given on resume."""

    allowed: list[str] = field(default_factory=list)
    refused: list[str] = field(default_factory=list)

    @property
    def unchanged(self) -> bool:
        return not self.allowed and not self.refused

    @property
    def is_extension(self) -> bool:
        return bool(self.allowed) and not self.refused

    def explain(self) -> str:
        """A message for the user: which fields changed and why a resume refuses them."""
        if self.unchanged:
            return "the campaign file is unchanged"
        lines = []
        if self.refused:
            lines.append(
                "these changes would change the meaning of earlier trials, so the campaign "
                "cannot be resumed with them (start a new campaign under another name): "
                + ", ".join(self.refused)
            )
        if self.allowed:
            lines.append("allowed with --extend: " + ", ".join(self.allowed))
        return "\n".join(lines)


def _flatten(value: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(value, dict):
        out: dict[str, Any] = {}
        for k, v in value.items():
            out.update(_flatten(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    return {prefix: value}


def compare_configs(old: CampaignConfig, new: CampaignConfig) -> ConfigDiff:
    """Classify every changed leaf field path as an allowed extension or a refused change."""
    a = _flatten(old.model_dump(mode="json"))
    b = _flatten(new.model_dump(mode="json"))
    allowed: list[str] = []
    refused: list[str] = []
    for path in sorted(set(a) | set(b)):
        if a.get(path) == b.get(path):
            continue
        ok = any(path == p or path.startswith(p + ".") for p in EXTENSION_PATHS)
        (allowed if ok else refused).append(path)
    return ConfigDiff(allowed=allowed, refused=refused)


def config_from_stored(yaml_text: str, where: str = "<stored campaign>") -> CampaignConfig:
    """Rebuild the config from the YAML text a database stored (no file checks)."""
    config: CampaignConfig = parse_campaign(yaml_text, where)
    return config
