"""Which estimator a campaign scores with, and whether it was trained on this tentacle.

A campaign file that names no ``estimator.checkpoint`` scores with the shipped estimator of
its tentacle's material (``CampaignConfig.estimator_name``). Before that rule, every such
campaign scored with ``dragonskin-affine`` whatever its material: ``pin_stored_estimator``
keeps such a campaign scoring with the estimator its trials were scored with
(``campaign_estimator_hash``), so a resume stays exact. ``estimator_mismatch`` compares the
checkpoint's header (the material and the length it was trained on) with the campaign's
tentacle; ``check_estimator_fits`` refuses a mismatch (or, for the material only, warns
where the file allows it), for ``check``, ``run`` and every worker alike (docs/estimator.md
says why).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from orchestrator.config import CampaignConfig, config_from_stored
from orchestrator.console.terminal import say
from orchestrator.errors import UserInputError

if TYPE_CHECKING:
    from orchestrator.store.store import CampaignRecord, Store

# What a campaign without ``estimator:`` scored with before the default followed the material.
LEGACY_DEFAULT = "dragonskin-affine"
# The estimator refuses a recording whose tentacle is longer or shorter than this fraction
# (FrozenEstimator.estimate); the campaign is refused on the same rule before any trial.
LENGTH_RTOL = 0.01


def estimator_mismatch(config: CampaignConfig, metadata: dict[str, Any]) -> tuple[str, str]:
    """(material problem, length problem) of a checkpoint for this campaign; '' where fine.

    A header without the field (a checkpoint from elsewhere) is not a mismatch: nothing
    says it is wrong.
    """
    trained_material = metadata.get("material")
    material = config.tentacle.material
    material_problem = ""
    if trained_material is not None and trained_material != material:
        material_problem = (
            f"{config.estimator_name} was trained on {trained_material}, but "
            f"tentacle.material is {material}"
        )
    trained_length = metadata.get("length_m")
    length_problem = ""
    if trained_length is not None and not np.isclose(
        config.length_m, float(trained_length), rtol=LENGTH_RTOL
    ):
        length_problem = (
            f"{config.estimator_name} was trained on a {float(trained_length) * 1000:g} mm "
            f"tentacle, but tentacle.length_mm is {config.tentacle.length_mm:g} mm"
        )
    return material_problem, length_problem


def check_estimator_fits(config: CampaignConfig, estimator: Any, where: str) -> str | None:
    """Refuse an estimator trained on another tentacle; the warning to show when the file
    allows another material (``estimator.allow_other_material``), else None.

    A length that differs is always refused: the estimator refuses every such recording.
    """
    material, length = estimator_mismatch(config, estimator.metadata)
    if length:
        raise UserInputError(
            f"{where}: estimator.checkpoint: {length} (it refuses recordings of another "
            "length); name an estimator trained on this tentacle (docs/estimator.md)"
        )
    if not material:
        return None
    if not config.estimator.allow_other_material:
        raise UserInputError(
            f"{where}: estimator.checkpoint: {material}: its shape, TWI and tip deflection "
            "would be off. Name an estimator trained on this material, or set "
            "estimator.allow_other_material: true to score with it anyway (docs/estimator.md)"
        )
    return f"estimator {material}: its scores will be off (docs/estimator.md)"


def campaign_estimator_hash(store: Store, record: CampaignRecord) -> str | None:
    """The estimator a campaign scores with: as recorded, else (a campaign from before the
    record was kept) the one its last scored trial used; None if nothing was scored."""
    _source, recorded = store.provenance(record.id)
    if recorded is not None:
        return recorded
    scored = [t for t in store.trials(record.id) if t.estimator_hash]
    return scored[-1].estimator_hash if scored else None


def pin_stored_estimator(
    store: Store, record: CampaignRecord, config: CampaignConfig
) -> CampaignConfig:
    """``config`` with ``estimator.checkpoint`` set to :data:`LEGACY_DEFAULT` where neither it
    nor the stored campaign file names one and the campaign's trials were scored with that
    estimator (a campaign from before the default followed the material); else ``config``."""
    from estimators.checkpoint import load_checkpoint
    from estimators.shipped import checkpoint_path

    if config.estimator.checkpoint is not None or config.estimator_name == LEGACY_DEFAULT:
        return config
    stored = config_from_stored(record.yaml_text, f"{record.name} (stored)")
    if stored.estimator.checkpoint is not None:
        return config
    recorded = campaign_estimator_hash(store, record)
    if (
        recorded is None
        or recorded != load_checkpoint(checkpoint_path(LEGACY_DEFAULT)).content_hash
    ):
        return config
    pinned = config.model_copy(
        # Allowed: its trials were scored with it, and one campaign keeps one estimator.
        update={
            "estimator": config.estimator.model_copy(
                update={"checkpoint": LEGACY_DEFAULT, "allow_other_material": True}
            )
        }
    )
    pinned._source = config.source
    return pinned


def estimator_for_resume(config: CampaignConfig, db_url: str) -> CampaignConfig:
    """``config`` pinned to its stored campaign's estimator (:func:`pin_stored_estimator`),
    read before anything is written; unchanged where there is no such campaign to resume
    (the resume itself says so)."""
    from orchestrator.store.store import Store, StoreError

    try:
        store = Store.open(db_url, create=False, readonly=True)
    except StoreError:
        return config
    try:
        record = store.get_campaign(config.name)
        if record is None:
            return config
        pinned = pin_stored_estimator(store, record, config)
    finally:
        store.close()
    if pinned is not config:
        say(
            f"note: campaign {config.name!r} began when a campaign without "
            f"estimator.checkpoint scored with {LEGACY_DEFAULT} whatever its material; it "
            "keeps scoring with it, so that its trials share one estimator"
        )
    return pinned
