"""Opening a campaign in the store: create it, or check that a resume may continue it.

A resume is refused when the campaign file changed in a way the stored trials cannot
follow, when another live process holds the campaign's lease, or when the estimator is not
the one the campaign scored with (unless the change is allowed, and then it is recorded).
"""

from __future__ import annotations

import logging

from orchestrator import __version__
from orchestrator.campaign.estimator_choice import campaign_estimator_hash, pin_stored_estimator
from orchestrator.campaign.twi_definition import pin_stored_twi, twi_hint
from orchestrator.config import (
    CampaignConfig,
    compare_configs,
    config_from_stored,
    config_hash,
)
from orchestrator.errors import UserInputError
from orchestrator.store.leases import DEFAULT_GRACE_S, LeaseHeld
from orchestrator.store.store import CampaignExists, CampaignRecord, Store

log = logging.getLogger("tentacle.campaign")


def open_campaign(
    store: Store,
    config: CampaignConfig,
    yaml_text: str,
    *,
    resume: bool,
    extend: bool,
    where: str,
    lease_owner: str | None = None,
    lease_grace_s: float = DEFAULT_GRACE_S,
    estimator_hash: str | None = None,
    allow_estimator_change: bool = False,
) -> CampaignRecord:
    """Create the campaign, or check that resuming it with this file is allowed.

    With ``lease_owner`` the campaign's lease is claimed first (with the creation, or before
    anything of a resume is written): a campaign another live process runs is refused.
    With ``estimator_hash`` a resume must score with the estimator the campaign began with.
    """
    record = store.get_campaign(config.name)
    shown = store.url.render_as_string(hide_password=True)
    exists = (
        f"{where}: a campaign named {config.name!r} already exists in {shown}; add "
        "--resume to continue it, or give the new campaign another name"
    )
    if record is None:
        if resume:
            raise UserInputError(
                f"{where}: no campaign named {config.name!r} in {shown} to resume "
                "(run it without --resume to start it)"
            )
        source = config.source.resolve().parent if config.source is not None else None
        try:
            return store.create_campaign(
                config.name,
                yaml_text,
                config_hash(config),
                __version__,
                source_dir=None if source is None else str(source),
                estimator_hash=estimator_hash,
                lease_owner=lease_owner,
                lease_grace_s=lease_grace_s,
            )
        except CampaignExists:  # another process created it between our look and our write
            raise UserInputError(exists + " (another process created it just now)") from None
    if not resume:
        raise UserInputError(exists)
    if lease_owner is not None:
        try:
            store.claim_lease(record.id, lease_owner, lease_grace_s)
        except LeaseHeld as exc:
            raise UserInputError(
                f"{where}: campaign {config.name!r} in {shown} is running in another "
                f"process: {exc}. Wait for it to end, or stop it (Ctrl-C) first"
            ) from None
    old = config_from_stored(record.yaml_text, f"{config.name} (stored)")
    old = pin_stored_twi(store, record, old)
    old = pin_stored_estimator(store, record, old)
    diff = compare_configs(old, config)
    if diff.refused:
        raise UserInputError(f"{where}: {diff.explain()}{twi_hint(diff, old)}")
    if diff.allowed and not extend:
        raise UserInputError(
            f"{where}: the campaign file changed since {config.name!r} started "
            f"({', '.join(diff.allowed)}); add --extend to continue under the new values"
        )
    if estimator_hash is not None:  # before the extension is written: refused, nothing is
        check_estimator(store, record, config, estimator_hash, allow_estimator_change, where)
    if diff.allowed:
        store.update_campaign_config(
            record.id, yaml_text, config_hash(config), __version__, "extended"
        )
        log.info("campaign %s extended: %s", config.name, ", ".join(diff.allowed))
    return record


def check_estimator(
    store: Store,
    record: CampaignRecord,
    config: CampaignConfig,
    estimator_hash: str,
    allow_change: bool,
    where: str,
) -> None:
    """Refuse to resume with an estimator other than the campaign's, unless allowed; an
    allowed change is recorded in the campaign's config history."""
    old = campaign_estimator_hash(store, record)
    if old == estimator_hash:
        return
    if old is None:
        store.record_estimator(record.id, estimator_hash)
        return
    if not allow_change:
        raise UserInputError(
            f"{where}: estimator.checkpoint {config.estimator_checkpoint_path()} has content "
            f"hash {estimator_hash}, but campaign {config.name!r} was scored with {old}: its "
            "trials would be scored by two estimators. Put the original checkpoint back, or "
            "add --allow-estimator-change to continue with this one (the change is recorded)"
        )
    store.record_estimator(
        record.id,
        estimator_hash,
        reason=f"estimator changed: {old} -> {estimator_hash} (--allow-estimator-change)",
    )
    log.warning(
        "campaign %s: estimator changed from %s to %s (--allow-estimator-change)",
        config.name,
        old,
        estimator_hash,
    )
