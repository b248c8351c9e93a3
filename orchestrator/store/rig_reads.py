"""Each trial's lease as a record: which worker ran it, on which rig, calibrated how.

``trial_leases`` (store/models.py) keeps, per trial a worker claimed, the worker's name, the
port, the rig's identity (IDENTIFY), the calibration it decoded with and the estimator it
scored with. ``tentacle results rigs`` reads them (orchestrator/reports/rig_agreement.py).
"""

from __future__ import annotations

import dataclasses
import json
from typing import TYPE_CHECKING, Any

from sqlalchemy import select

from orchestrator.store import schema
from orchestrator.store.models import TrialLease

if TYPE_CHECKING:
    from orchestrator.store.store import Store


@dataclasses.dataclass(frozen=True)
class LeaseRecord:
    trial_id: int
    worker: str
    rig: str | None
    rig_identity: str | None
    calibration: dict[str, Any] | None
    estimator_hash: str | None


def trial_leases(store: Store, campaign_id: int) -> list[LeaseRecord]:
    """The campaign's trial leases in trial id order (none before the workers' revision)."""
    if not schema.reached(store.revision, schema.WORKERS_REVISION):
        return []
    with store.reading() as s:
        rows = s.scalars(
            select(TrialLease)
            .where(TrialLease.campaign_id == campaign_id)
            .order_by(TrialLease.trial_id)
        ).all()
        return [
            LeaseRecord(
                trial_id=r.trial_id,
                worker=r.worker,
                rig=r.rig,
                rig_identity=r.rig_identity,
                calibration=None if r.calibration_json is None else json.loads(r.calibration_json),
                estimator_hash=r.estimator_hash,
            )
            for r in rows
        ]
