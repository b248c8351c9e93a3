"""The campaign file's ``rigs:`` section: how several rigs on one campaign differ.

Every worker runs the same campaign file (docs/multi-rig.md); what is its own rig's comes
from here, by the worker's name (``--worker NAME``):

```yaml
rigs:
  differ: true            # the rig is an input of the model (each rig its own landscape)
  cross_check_every: 4    # every 4th new slot re-measures a setting another rig measured
  overrides:
    tank-b:
      port: /dev/ttyACM1
      calibration: {load: {counts_per_newton: 2100}}
      estimator: {checkpoint: tank-b-affine.ckpt}
```

An override replaces the file's ``rig.port``, ``rig.calibration`` or ``estimator`` block
whole for that worker (a block left out keeps the file's). ``differ: false`` (the default)
treats the rigs as one instrument: one model, and a proposal is for whichever rig claims.
"""

from __future__ import annotations

from pydantic import Field, field_validator

from orchestrator.config.schema import CalibrationConfig, ConfigModel, EstimatorConfig
from orchestrator.plain_text import PlainName


class RigOverride(ConfigModel):
    """One worker's own rig settings; a block left out keeps the campaign file's."""

    port: PlainName | None = Field(default=None, min_length=1)
    calibration: CalibrationConfig | None = None
    estimator: EstimatorConfig | None = None


class RigsConfig(ConfigModel):
    # The rigs' landscapes may differ (another tentacle, another tank, another estimator):
    # the rig becomes a categorical input of the GP and each proposal is for the rig that
    # claims it. False: the rigs are one instrument and share one model.
    differ: bool = False
    # Every N-th new slot re-measures, on the claiming rig, the best setting another rig
    # measured and this one has not: the pairs `tentacle results rigs` compares. 0: never.
    cross_check_every: int = Field(default=0, ge=0, le=1000)
    # Per-worker settings, keyed by the worker's name (`tentacle run --worker NAME`).
    overrides: dict[PlainName, RigOverride] = Field(default_factory=dict)

    @field_validator("overrides")
    @classmethod
    def _names(cls, value: dict[str, RigOverride]) -> dict[str, RigOverride]:
        for name in value:
            if not name.strip() or len(name) > 200:
                raise ValueError(f"a worker name must be 1 to 200 characters, got {name!r}")
        return value
