"""The results database: SQLAlchemy models, the Store API, npy blobs, schema versions.

Import-light: names load on first use (PEP 562), so ``orchestrator.store.quick`` (the
stdlib-sqlite3 listing behind ``tentacle results list``) imports neither SQLAlchemy nor
numpy; no torch anywhere, and alembic only when a database needs creating or upgrading.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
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

_WHERE = {
    "decode_npy": "blobs",
    "encode_npy": "blobs",
    "CAMPAIGN_STATUSES": "models",
    "FINAL_STATUSES": "models",
    "TRIAL_STATUSES": "models",
    "HEAD_REVISION": "schema",
    "KNOWN_REVISIONS": "schema",
    "SchemaTooNew": "schema",
    "CampaignRecord": "store",
    "RescoreRecord": "store",
    "Store": "store",
    "StoreError": "store",
    "TrialRecord": "store",
}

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


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        module = importlib.import_module(f"orchestrator.store.{_WHERE[name]}")
        return getattr(module, name)
    raise AttributeError(f"module 'orchestrator.store' has no attribute {name!r}")
