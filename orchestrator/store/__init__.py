"""The results database: SQLAlchemy models, the Store API, npy blobs, schema versions.

Import-light: no torch, no alembic until a database needs creating or upgrading.
"""

from orchestrator.store.blobs import decode_npy, encode_npy
from orchestrator.store.models import CAMPAIGN_STATUSES, FINAL_STATUSES, TRIAL_STATUSES
from orchestrator.store.schema import HEAD_REVISION, KNOWN_REVISIONS, SchemaTooNew
from orchestrator.store.store import (
    CampaignRecord,
    RescoreRecord,
    Store,
    StoreError,
    TrialRecord,
)

__all__ = [
    "CAMPAIGN_STATUSES",
    "FINAL_STATUSES",
    "HEAD_REVISION",
    "KNOWN_REVISIONS",
    "TRIAL_STATUSES",
    "CampaignRecord",
    "RescoreRecord",
    "SchemaTooNew",
    "Store",
    "StoreError",
    "TrialRecord",
    "decode_npy",
    "encode_npy",
]
