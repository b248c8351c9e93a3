"""The campaign file's sections as pydantic models: what each field means, its unit, its bounds.

Every model is strict and frozen and refuses unknown keys. Units are the user's (mm, deg,
Hz); ``CampaignConfig`` (orchestrator/config/campaign.py) assembles the sections and offers
SI views of them.
"""

from __future__ import annotations

import datetime as dt
import math
from typing import TYPE_CHECKING, Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from orchestrator.config.wave_fields import (
    WAVE_FIELDS,
    ConstraintText,
    Pair,
    ShapeList,
    ShapeName,
)
from orchestrator.optimiser.acquisitions import ACQUISITIONS
from orchestrator.plain_text import PlainName

# The natural bending frequency in air the paper measured for each material (Hz).
DEFAULT_F0_HZ: dict[str, float] = {"dragonskin": 3.2, "ecoflex": 2.7}


class ConfigModel(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, strict=True)


# ---------------------------------------------------------------------------- tentacle


class TentacleConfig(ConfigModel):
    material: Literal["dragonskin", "ecoflex", "other"]
    length_mm: float = Field(default=220.0, gt=0, le=5000)
    root_diameter_mm: float = Field(default=24.0, gt=0, le=500)
    # Natural bending frequency in air; defaults to the paper's value for the material.
    f0_hz: float | None = Field(default=None, gt=0, le=100)

    @property
    def length_m(self) -> float:
        return self.length_mm / 1000.0

    @property
    def resolved_f0_hz(self) -> float:
        if self.f0_hz is not None:
            return self.f0_hz
        return DEFAULT_F0_HZ[self.material]


# ---------------------------------------------------------------------------- rig


class PressureCalibrationConfig(ConfigModel):
    supply_v: float | None = Field(default=None, gt=0)
    vref_v: float | None = Field(default=None, gt=0)
    adc_bits: int | None = Field(default=None, ge=8, le=32)
    sensitivity_per_kpa: float | None = Field(default=None, gt=0)
    offset_fraction: float | None = None


class LoadCalibrationConfig(ConfigModel):
    counts_per_newton: float | None = Field(default=None, gt=0)
    offset_counts: float | None = None


class ServoCalibrationConfig(ConfigModel):
    counts_per_rev: int | None = Field(default=None, ge=16)
    center_counts: int | None = Field(default=None, ge=0)


class CalibrationConfig(ConfigModel):
    """Overrides of drivers.calibration's defaults; a field left out keeps the default."""

    pressure: PressureCalibrationConfig = PressureCalibrationConfig()
    load: LoadCalibrationConfig = LoadCalibrationConfig()
    servo: ServoCalibrationConfig = ServoCalibrationConfig()

    def to_rig_calibration(self) -> Any:
        """The drivers' ``RigCalibration`` with these overrides applied."""
        from dataclasses import replace

        from drivers.calibration import RigCalibration

        base = RigCalibration()

        def _set(obj: Any, part: ConfigModel) -> Any:
            changes = {k: v for k, v in part.model_dump().items() if v is not None}
            return replace(obj, **changes)

        return RigCalibration(
            pressure=_set(base.pressure, self.pressure),
            load=_set(base.load, self.load),
            servo=_set(base.servo, self.servo),
        )


class LimitsConfig(ConfigModel):
    """Safety limits of the rig; no proposal may leave them."""

    max_amplitude_deg: float = Field(default=40.0, gt=0, le=90)
    max_frequency_hz: float = Field(default=8.0, gt=0, le=50)
    # The triangle's angular speed is 4*A*f; the paper's servo could not follow 30 deg past 5 Hz.
    max_speed_deg_s: float = Field(default=720.0, gt=0, le=20000)
    min_offset_deg: float = Field(default=-45.0, ge=-90, le=90)
    max_offset_deg: float = Field(default=45.0, ge=-90, le=90)

    def to_safety_limits(self) -> Any:
        """The driver's :class:`~drivers.limits.SafetyLimits` of these (SI inside)."""
        from drivers.limits import SafetyLimits

        return SafetyLimits.from_degrees(
            max_amplitude_deg=self.max_amplitude_deg,
            max_frequency_hz=self.max_frequency_hz,
            max_speed_deg_s=self.max_speed_deg_s,
            min_offset_deg=self.min_offset_deg,
            max_offset_deg=self.max_offset_deg,
        )


class TimeoutsConfig(ConfigModel):
    connect_s: float = Field(default=5.0, gt=0, le=600)
    read_s: float = Field(
        default=0.5, gt=0, le=60
    )  # a read that returns short after this is a stall
    trial_slack_s: float = Field(
        default=10.0, ge=0, le=3600
    )  # allowed beyond the wave's own duration
    reconnect_attempts: int = Field(default=5, ge=0, le=1000)
    reconnect_backoff_s: float = Field(default=1.0, ge=0, le=600)
    # How long a run waits for a pressed emergency stop to be released before it stops
    # (resumably); the servo is parked all the while.
    estop_wait_s: float = Field(default=1800.0, ge=0, le=86_400)


class RecordingRuleConfig(ConfigModel):
    """What a recording may lose and still be scored (docs/protocol.md, "What counts as a
    valid recording", has the measurement behind the defaults)."""

    max_dropped_fraction: float = Field(default=0.10, ge=0, lt=1)  # of the samples the wave played
    max_gap_s: float = Field(default=0.02, ge=0, le=10)  # the longest run of lost samples


class RigConfig(ConfigModel):
    port: PlainName = Field(min_length=1)  # `sim://dragonskin?seed=1`, `/dev/ttyACM0`, `usb:SERIAL`
    baud: int = Field(default=1_000_000, gt=0)  # 16 MHz / 16 exactly: docs/firmware.md
    sample_rate_hz: float = Field(default=1000.0, gt=0, le=100_000)
    calibration: CalibrationConfig = CalibrationConfig()
    limits: LimitsConfig = LimitsConfig()
    timeouts: TimeoutsConfig = TimeoutsConfig()
    recording: RecordingRuleConfig = RecordingRuleConfig()
    # Written by `tentacle rig calibrate` (docs/firmware.md, section 3); relative to the file.
    calibration_file: PlainName | None = Field(default=None, min_length=1)
    calibration_max_age_days: float = Field(default=30.0, gt=0, le=36_500)

    @field_validator("port")
    @classmethod
    def _sim_port_opens(cls, value: str) -> str:
        # The sim port's own parser: a URL passing here is one the simulated port opens.
        if value.startswith("sim://"):
            from drivers.sim.protocol_sim import parse_sim_url

            parse_sim_url(value)
        elif value.startswith("simavr://"):
            from drivers.sim.protocol_simavr import parse_simavr_url

            parse_simavr_url(value)
        elif value.startswith("usb:"):
            from drivers.usb_port import usb_serial

            usb_serial(value)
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

    @property
    def virtual_time(self) -> bool:
        """Whether the rig's clock is virtual: a ``sim://`` port without ``realtime=1``. The
        runner then skips the protocol's settle and rest waits (they would only waste the
        host's time); a real-time twin waits them out, as a tank does."""
        if not self.simulated:
            return False
        from drivers.sim.protocol_sim import parse_sim_url

        return not parse_sim_url(self.port)[2]


# ---------------------------------------------------------------------------- search space


# How people write the frequency ratio; the file's spelling is `unit: ratio`.
_RATIO_SPELLINGS = ("f/f0", "f/f_0", "f/fo", "ratio(f/f0)", "f_over_f0", "fratio")


class FrequencyAxis(ConfigModel):
    """A continuous range (``min``/``max``) or a set of ``values``, in Hz or as f/f0."""

    min: float | None = Field(default=None, gt=0)
    max: float | None = Field(default=None, gt=0)
    values: list[Annotated[float, Field(gt=0)]] | None = Field(default=None, min_length=1)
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

    def form_errors(self) -> list[tuple[tuple[str, ...], str]]:
        return _axis_errors(self.min, self.max, self.values)


class AmplitudeAxis(ConfigModel):
    """A continuous range (``min``/``max``) or a set of ``values``, in degrees."""

    min: float | None = Field(default=None, ge=0)
    max: float | None = Field(default=None, gt=0)
    values: list[Annotated[float, Field(gt=0)]] | None = Field(default=None, min_length=1)

    def form_errors(self) -> list[tuple[tuple[str, ...], str]]:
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


class RangeConfig(ConfigModel):
    min: float | None = None
    max: float | None = None


class AbandonedRegion(ConfigModel):
    """A region never to propose (it harms the tentacle). An axis left out spans everything.

    Frequencies are in the search space's frequency unit; a single setting is min == max.
    """

    frequency: RangeConfig = RangeConfig()
    amplitude_deg: RangeConfig = RangeConfig()
    reason: str = ""


class SearchSpaceConfig(ConfigModel):
    frequency: FrequencyAxis
    amplitude_deg: AmplitudeAxis
    abandoned: list[AbandonedRegion] = []
    # The wave beyond (f, A) (orchestrator/config/wave_fields.py): a fixed value or a range
    # each; absent, out of the dump and the hash, and the protocol's wave as before.
    offset_deg: float | Pair | None = Field(default=None, exclude_if=lambda v: v is None)
    shape: ShapeName | ShapeList | None = Field(default=None, exclude_if=lambda v: v is None)
    rise_fraction: float | Pair | None = Field(default=None, exclude_if=lambda v: v is None)
    linear_constraints: list[ConstraintText] | None = Field(
        default=None, min_length=1, max_length=16, exclude_if=lambda v: v is None
    )

    @property
    def searches_wave(self) -> bool:
        """Whether the file names any of the wave's fields (the wave proposer's campaign)."""
        return any(getattr(self, name) is not None for name in WAVE_FIELDS)


# ---------------------------------------------------------------------------- objective etc.


class ObjectiveConfig(ConfigModel):
    # swim_speed: the free robot's (the robot: section, orchestrator/config/robot.py).
    metric: Literal["twi", "tip_deflection", "thrust", "swim_speed"] = "twi"
    direction: Literal["maximize", "minimize"] = "maximize"


class TwiConfig(ConfigModel):
    """Which field of the estimated shape the TWI decomposes, and in which frame.

    The defaults are the project's definition (``estimators.metrics.DEFAULT_FIELD`` and
    ``DEFAULT_FRAME``, settled in docs/twin-calibration.md; a test keeps them equal); a lab
    whose paper used another can name it here.
    """

    field: Literal["displacement", "angle", "curvature"] = "angle"
    frame: Literal["lab", "root"] = "lab"


class GridPoint(ConfigModel):
    frequency: float = Field(gt=0)  # in the search space's frequency unit
    amplitude_deg: float = Field(gt=0)


class SweepConfig(ConfigModel):
    """A regular sweep: frequencies from start to stop in steps, at each listed amplitude."""

    frequency_start: float = Field(gt=0)
    frequency_stop: float = Field(gt=0)
    frequency_step: float = Field(gt=0)
    amplitude_deg: list[Annotated[float, Field(gt=0)]] = Field(min_length=1)

    def points(self) -> list[tuple[float, float]]:
        n = math.floor((self.frequency_stop - self.frequency_start) / self.frequency_step + 1e-9)
        freqs = [round(self.frequency_start + i * self.frequency_step, 12) for i in range(n + 1)]
        return [(f, a) for a in self.amplitude_deg for f in freqs]


# The names the acquisitions' registry knows (a torch-free table; a new acquisition is one new
# module there). mypy cannot read a Literal built from a tuple, so it sees a str.
if TYPE_CHECKING:
    AcquisitionName = str
else:
    AcquisitionName = Literal[ACQUISITIONS]


class PriorConfig(ConfigModel):
    """``optimiser.prior``: a twin's landscape as a second task of the GP (docs/campaign-file.md,
    orchestrator/optimiser/task_prior.py)."""

    # A preset file (``tentacle twin fit``'s .yaml, relative to the campaign file) or a
    # shipped preset name.
    twin: PlainName = Field(min_length=1, max_length=1000)
    # How many settings of the space the twin is evaluated at (once per campaign).
    points: int = Field(default=24, ge=4, le=256)
    # Below this fitted rig-twin correlation the proposal uses the plain GP.
    min_correlation: float = Field(default=0.5, ge=0, le=1)

    @field_validator("twin")
    @classmethod
    def _preset(cls, value: str) -> str:
        from drivers.sim.preset_file import is_preset_file
        from drivers.sim.presets import PRESETS

        if not is_preset_file(value) and value not in PRESETS:
            raise ValueError(
                f"expected a twin preset file (.yaml, from `tentacle twin fit`) or one of "
                f"{sorted(PRESETS)}, got {value!r}"
            )
        return value


class OptimiserConfig(ConfigModel):
    acquisition: AcquisitionName = "ei_plus"
    exploration_ratio: float = Field(default=0.8, ge=0, le=10)
    initial_design: int = Field(default=4, ge=1, le=1000)
    seed: int = Field(default=0, ge=0, le=2**32 - 1)
    ucb_beta: float = Field(default=2.0, gt=0, le=100)
    grid: list[GridPoint] | None = Field(default=None, min_length=1)
    sweep: SweepConfig | None = None
    # The approval gate (docs/campaigns.md): each proposal waits for `tentacle approve`; after
    # approve_timeout_s unanswered the campaign pauses (stopped, resumable). How a campaign
    # is operated, not what a trial means: out of the dump, so out of the config hash.
    approve: bool = Field(default=False, exclude=True)
    approve_timeout_s: float = Field(default=3600.0, gt=0, le=7 * 86400, exclude=True)
    # A twin's landscape as a prior; left out of the dump when absent, so a file without it
    # keeps its config hash.
    prior: PriorConfig | None = Field(default=None, exclude_if=lambda v: v is None)

    def grid_points(self) -> list[tuple[float, float]]:
        """(frequency in the space's unit, amplitude_deg) for acquisition ``grid``, in order."""
        if self.grid is not None:
            return [(p.frequency, p.amplitude_deg) for p in self.grid]
        if self.sweep is not None:
            return self.sweep.points()
        return []


class ProtocolConfig(ConfigModel):
    tare: bool = True
    settle_s: float = Field(default=2.0, ge=0, le=3600)
    warmup_cycles: int = Field(default=2, ge=0, le=10_000)
    measured_cycles: int = Field(default=10, ge=1, le=100_000)
    rest_s: float = Field(default=5.0, ge=0, le=3600)
    offset_deg: float = Field(default=0.0, ge=-90, le=90)


class EstimatorConfig(ConfigModel):
    # A path relative to the campaign file, or a shipped name resolving to estimators/frozen/;
    # left out, the shipped estimator of the tentacle's material (``CampaignConfig
    # .estimator_name``; a material without one must name a checkpoint).
    checkpoint: str | None = Field(default=None, min_length=1)
    # An estimator trained on another material is refused unless this says the lab means it
    # (its scores are off: docs/estimator.md, "Which estimator a campaign scores with").
    allow_other_material: bool = False


class BudgetConfig(ConfigModel):
    max_trials: int | None = Field(default=30, ge=1, le=1_000_000)
    max_hours: float | None = Field(default=None, gt=0, le=24 * 365)
    # A clock time ("07:30", the next one after the campaign starts) or an ISO date-time.
    stop_at: str | None = None
    # How many trials may run at once on the campaign's workers (docs/multi-rig.md).
    max_concurrent: int = Field(default=1, ge=1, le=1000)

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


class FailureBudgetConfig(ConfigModel):
    max_consecutive: int = Field(default=3, ge=1, le=100_000)
    max_total: int = Field(default=10, ge=1, le=1_000_000)
    retries: int = Field(default=1, ge=0, le=100)  # re-runs of a failed setting before moving on
