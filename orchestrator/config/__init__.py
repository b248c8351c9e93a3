"""The campaign file: pydantic models, YAML loading with file:line: field-path errors, hashing.

A campaign file is the whole description of an experiment. It is validated completely before
anything is touched (no database, no port), and every error names the file, the line and the
dotted field path, says what was expected and what was found, and suggests the nearest known
key for a misspelt one. Units at this edge are the user's (mm, deg, Hz); ``CampaignConfig``
offers SI views (``length_m``, ``frequency_bounds_hz``) so the code inside stays in SI.

``config_hash`` fingerprints the validated model (canonical JSON, sha256) so a resume can tell
whether the file changed; ``compare_configs`` says whether a change is an allowed extension
(budget, time-outs, port) or one that would change the meaning of earlier trials.

One module per job:

| module | job |
|---|---|
| `schema.py` | the sections of the file as pydantic models (fields, units, bounds) |
| `campaign.py` | `CampaignConfig`, the whole file: its SI views and checkpoint path |
| `checks.py` | rules that tie several fields together |
| `yaml_errors.py` | line numbers of every field, pydantic errors in the user's words |
| `loading.py` | `load_campaign`, `parse_campaign`, `config_from_stored` |
| `diff.py` | `config_hash`, `compare_configs` (what a resume may change) |
"""

from __future__ import annotations

from estimators.shipped import CHECKPOINT_SUFFIX, FROZEN_DIR
from orchestrator.config.campaign import CampaignConfig, resolve_checkpoint
from orchestrator.config.diff import (
    EXTENSION_PATHS,
    ConfigDiff,
    canonical_json,
    compare_configs,
    config_hash,
)
from orchestrator.config.loading import (
    MAX_CAMPAIGN_BYTES,
    config_from_stored,
    load_campaign,
    parse_campaign,
)
from orchestrator.config.schema import (
    DEFAULT_F0_HZ,
    AbandonedRegion,
    AmplitudeAxis,
    BudgetConfig,
    CalibrationConfig,
    EstimatorConfig,
    FailureBudgetConfig,
    FrequencyAxis,
    GridPoint,
    LimitsConfig,
    LoadCalibrationConfig,
    ObjectiveConfig,
    OptimiserConfig,
    PressureCalibrationConfig,
    ProtocolConfig,
    RangeConfig,
    RecordingRuleConfig,
    RigConfig,
    SearchSpaceConfig,
    ServoCalibrationConfig,
    SweepConfig,
    TentacleConfig,
    TimeoutsConfig,
    TwiConfig,
)
from orchestrator.config.yaml_errors import Marks, marks_of

__all__ = [
    "CHECKPOINT_SUFFIX",
    "DEFAULT_F0_HZ",
    "EXTENSION_PATHS",
    "FROZEN_DIR",
    "MAX_CAMPAIGN_BYTES",
    "AbandonedRegion",
    "AmplitudeAxis",
    "BudgetConfig",
    "CalibrationConfig",
    "CampaignConfig",
    "ConfigDiff",
    "EstimatorConfig",
    "FailureBudgetConfig",
    "FrequencyAxis",
    "GridPoint",
    "LimitsConfig",
    "LoadCalibrationConfig",
    "Marks",
    "ObjectiveConfig",
    "OptimiserConfig",
    "PressureCalibrationConfig",
    "ProtocolConfig",
    "RangeConfig",
    "RecordingRuleConfig",
    "RigConfig",
    "SearchSpaceConfig",
    "ServoCalibrationConfig",
    "SweepConfig",
    "TentacleConfig",
    "TimeoutsConfig",
    "TwiConfig",
    "canonical_json",
    "compare_configs",
    "config_from_stored",
    "config_hash",
    "load_campaign",
    "marks_of",
    "parse_campaign",
    "resolve_checkpoint",
]
