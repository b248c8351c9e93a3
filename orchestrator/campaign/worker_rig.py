"""One worker's own rig: the campaign file with its ``rigs.overrides[NAME]`` applied.

Every worker runs the same campaign file (docs/multi-rig.md). What is its own rig's comes
from the file's ``rigs.overrides`` by the worker's name: the port, the calibration block and
the estimator block, each replacing the file's block whole (a block left out keeps the
file's). ``--rig PORT`` still wins over both ports. The campaign itself (its stored file,
its hash, what ``join_campaign`` compares) stays the file's; only the worker runs with this.
"""

from __future__ import annotations

from typing import Any

from orchestrator.config import CampaignConfig


def worker_config(config: CampaignConfig, name: str, port: str | None) -> CampaignConfig:
    """The campaign as worker ``name`` runs it: its override applied, then ``--rig``."""
    override = config.rigs.overrides.get(name)
    rig: dict[str, Any] = {}
    top: dict[str, Any] = {}
    if override is not None:
        if override.port is not None:
            rig["port"] = override.port
        if override.calibration is not None:
            rig["calibration"] = override.calibration
        if override.estimator is not None:
            top["estimator"] = override.estimator
    if port is not None:
        rig["port"] = port
    if not rig and not top:
        return config
    out = config.model_copy(update={"rig": config.rig.model_copy(update=rig), **top})
    out._source = config.source  # a relative checkpoint is the campaign file's folder's
    return out


def override_path(config: CampaignConfig, name: str, block: str) -> str | None:
    """``rigs.overrides.NAME.BLOCK`` when worker ``name`` overrides that block, else None:
    where an error in the block a worker really uses is to be looked for."""
    override = config.rigs.overrides.get(name)
    if override is None or getattr(override, block) is None:
        return None
    return f"rigs.overrides.{name}.{block}"
