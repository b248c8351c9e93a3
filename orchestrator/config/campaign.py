"""``CampaignConfig``: the whole campaign file, its SI views and its checkpoint path."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import Field, PrivateAttr, field_validator, model_validator

from estimators.shipped import checkpoint_path, default_for_material
from orchestrator.alerts import AlertsConfig
from orchestrator.config.outcomes import (
    CONSTRAINTS_FIELD,
    OBJECTIVES_FIELD,
    ConstraintsList,
    ObjectivesList,
)
from orchestrator.config.rigs import RigsConfig
from orchestrator.config.robot import RobotConfig
from orchestrator.config.schema import (
    BudgetConfig,
    ConfigModel,
    EstimatorConfig,
    FailureBudgetConfig,
    ObjectiveConfig,
    OptimiserConfig,
    ProtocolConfig,
    RigConfig,
    SearchSpaceConfig,
    TentacleConfig,
    TwiConfig,
)
from orchestrator.plain_text import PlainName


class CampaignConfig(ConfigModel):
    name: PlainName = Field(min_length=1, max_length=200, pattern=r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$")
    tentacle: TentacleConfig
    rig: RigConfig
    search_space: SearchSpaceConfig
    objective: ObjectiveConfig = ObjectiveConfig()
    # Several objectives and outcome constraints (orchestrator/config/outcomes.py): absent,
    # out of the dump and the hash, so a file without them means what it always meant.
    objectives: ObjectivesList | None = OBJECTIVES_FIELD
    constraints: ConstraintsList | None = CONSTRAINTS_FIELD
    twi: TwiConfig = TwiConfig()
    optimiser: OptimiserConfig = OptimiserConfig()
    protocol: ProtocolConfig = ProtocolConfig()
    estimator: EstimatorConfig = EstimatorConfig()
    budget: BudgetConfig = BudgetConfig()
    failure_budget: FailureBudgetConfig = FailureBudgetConfig()
    # How several rigs on this campaign differ, per worker (orchestrator/config/rigs.py).
    rigs: RigsConfig = RigsConfig()
    # The three-tentacle robot instead of the tank (orchestrator/config/robot.py); absent,
    # out of the dump and the hash, so a file without it means what it always meant.
    robot: RobotConfig | None = Field(default=None, exclude_if=lambda v: v is None)
    database: PlainName = "sqlite:///results.db"
    # How long a run waits for the database when it stops answering (a server restart, an
    # SQLite lock held past the busy timeout) before it stops, resumable (exit 75). Not in
    # the hash: how patient a run is changes nothing a trial means.
    database_outage_s: float = Field(default=120.0, ge=0, le=86_400, exclude=True)
    # Who to tell when the campaign ends or stalls (docs/dashboard.md). Excluded from the
    # dump, so from the config hash: alerts change nothing a trial means.
    alerts: AlertsConfig | None = Field(default=None, exclude=True)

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

    @model_validator(mode="after")
    def _first_objective(self) -> CampaignConfig:
        # With objectives: the first stands for the campaign's objective wherever one is
        # read (the trial's objective column, best, the live panel); objective: itself is
        # refused beside objectives: (outcome_checks reads model_fields_set, unchanged).
        if self.objectives is not None and "objective" not in self.model_fields_set:
            first = self.objectives[0]
            object.__setattr__(
                self, "objective", ObjectiveConfig(metric=first.metric, direction=first.direction)
            )
        return self

    @property
    def has_outcomes(self) -> bool:
        """Several objectives or outcome constraints: the outcome proposer's campaign."""
        return self.objectives is not None or self.constraints is not None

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
        vals: list[float | None] = (
            [*axis.values] if axis.values is not None else [axis.min, axis.max]
        )
        hz = [self.frequency_to_hz(float(v)) for v in vals if v is not None]
        return min(hz), max(hz)

    @property
    def amplitude_bounds_deg(self) -> tuple[float, float]:
        axis = self.search_space.amplitude_deg
        vals: list[float | None] = (
            [*axis.values] if axis.values is not None else [axis.min, axis.max]
        )
        return min(v for v in vals if v is not None), max(v for v in vals if v is not None)

    @property
    def max_speed_deg_s(self) -> float:
        """The servo speed limit ``4 * A * f``: the rig's, or the robot's servos' if lower."""
        limit = self.rig.limits.max_speed_deg_s
        return limit if self.robot is None else min(limit, self.robot.servo_max_speed_deg_s)

    @property
    def max_speed_field(self) -> str:
        """The field that sets ``max_speed_deg_s``: the robot servos' when the ``robot:``
        section's limit is the lower (or equal) one, else the rig's."""
        robot = self.robot
        if robot is not None and robot.servo_max_speed_deg_s <= self.rig.limits.max_speed_deg_s:
            return "robot.servo_max_speed_deg_s"
        return "rig.limits.max_speed_deg_s"

    def offset_deg_for(self, amplitude_deg: float) -> float:
        """The wave's offset at an amplitude: the protocol's, or the robot controller's."""
        if self.robot is None:
            return self.protocol.offset_deg
        return self.robot.offset_deg(amplitude_deg)

    def safety_limits(self) -> Any:
        """The driver's ``SafetyLimits``: rig.limits, with the robot servos' speed limit."""
        import math
        from dataclasses import replace

        limits = self.rig.limits.to_safety_limits()
        if self.robot is None:
            return limits
        return replace(limits, max_speed_rad_s=math.radians(self.max_speed_deg_s))

    def speed_limit_removes(self) -> float:
        """Fraction of the search space above the servo speed limit (see space_coverage)."""
        from orchestrator.config.space_coverage import Axis, speed_limit_removed_fraction

        fa, aa = self.search_space.frequency, self.search_space.amplitude_deg
        f_values = None if fa.values is None else [self.frequency_to_hz(v) for v in fa.values]
        return speed_limit_removed_fraction(
            Axis.of(*self.frequency_bounds_hz, f_values),
            Axis.of(*self.amplitude_bounds_deg, aa.values),
            self.max_speed_deg_s,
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

    @property
    def estimator_name(self) -> str:
        """The checkpoint the campaign scores with: the file's ``estimator.checkpoint``, else
        the shipped estimator of the tentacle's material (a cross-check refuses a material
        with none shipped)."""
        if self.estimator.checkpoint is not None:
            return self.estimator.checkpoint
        default = default_for_material(self.tentacle.material)
        if default is None:
            raise ValueError(f"no shipped estimator for material {self.tentacle.material!r}")
        return default

    def estimator_checkpoint_path(self) -> Path:
        """The checkpoint file: a shipped name, or a path relative to the campaign file."""
        return resolve_checkpoint(self.estimator_name, self._source)


def resolve_checkpoint(checkpoint: str, campaign_file: Path | None) -> Path:
    """A shipped name, or a path relative to the campaign file (estimators.shipped's rule)."""
    folder = campaign_file.resolve().parent if campaign_file is not None else None
    return checkpoint_path(checkpoint, folder)
