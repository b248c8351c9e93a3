"""Which TWI definition a campaign's stored scores used, so a resume never mixes two.

Every stored score names the TWI's frame (``Scores.frame``) and, since the TWI of the
tangent angle became a candidate, its field (``Scores.field``); a score stored before that
has no field and is a displacement TWI. A campaign file names its definition in ``twi:``
(``orchestrator.config.TwiConfig``), whose defaults are the project's. A campaign stored
before that key existed re-parses with today's defaults, which may not be what its trials
were scored with: ``pin_stored_twi`` puts the trials' own definition back into the stored
config before a resume compares it with the file, so a changed definition is refused as
any other meaning-changing edit would be.
"""

from __future__ import annotations

from typing import Any

import yaml

from orchestrator.config import CampaignConfig, ConfigDiff, TwiConfig
from orchestrator.trial_state import TrialStatus


def recorded_twi_definition(scores: dict[str, Any]) -> tuple[str, str]:
    """(field, frame) of a stored score's TWI; no field: the displacement (older scores)."""
    return str(scores.get("field", "displacement")), str(scores.get("frame", "lab"))


def pin_stored_twi(store: Any, record: Any, old: CampaignConfig) -> CampaignConfig:
    """``old`` with its ``twi`` set to what the stored trials were scored with, when the
    stored campaign file did not name it (it then means whatever the defaults were)."""
    try:
        stored = yaml.safe_load(record.yaml_text)
    except yaml.YAMLError:
        return old
    if isinstance(stored, dict) and "twi" in stored:
        return old
    for trial in store.trials(record.id):
        if trial.status == TrialStatus.COMPLETED and trial.scores:
            field, frame = recorded_twi_definition(trial.scores)
            if (field, frame) == (old.twi.field, old.twi.frame):
                return old
            # Validated like the file's own key: stored strings, not the config's literals.
            twi = TwiConfig.model_validate({"field": field, "frame": frame})
            return old.model_copy(update={"twi": twi})
    return old


def twi_hint(diff: ConfigDiff, old: CampaignConfig) -> str:
    """What to write in the file to continue under the stored trials' TWI definition."""
    if not any(path.startswith("twi.") for path in diff.refused):
        return ""
    return (
        f"\nthe campaign's trials were scored with the TWI of the {old.twi.frame}-frame "
        f"{old.twi.field}: add 'twi: {{field: {old.twi.field}, frame: {old.twi.frame}}}' to "
        "the file to continue under it ('tentacle results rescore' recomputes the stored "
        "trials under another definition, beside the originals)"
    )
