"""A campaign's fingerprint (canonical JSON, sha256) and what a resume may change."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from typing import Any

from orchestrator.config.campaign import CampaignConfig


def canonical_json(config: CampaignConfig) -> str:
    """The validated model as canonical JSON: sorted keys, defaults filled in, no spaces."""
    return json.dumps(config.model_dump(mode="json"), sort_keys=True, separators=(",", ":"))


def config_hash(config: CampaignConfig) -> str:
    """sha256 of the canonical JSON: equal for files that mean the same campaign."""
    return hashlib.sha256(canonical_json(config).encode("utf-8")).hexdigest()


# Field paths a resume may change (prefix match): they extend or operate the campaign without
# changing what an earlier trial means. Everything else is meaning-changing.
EXTENSION_PATHS: tuple[str, ...] = (
    "budget",
    "failure_budget",
    "rig.port",
    "rig.baud",
    "rig.timeouts",
    "rig.recording",
    "rig.limits",
    "protocol.rest_s",
    "database",
)


@dataclass(frozen=True)
class ConfigDiff:
    """What changed between the stored campaign and the file given on resume."""

    allowed: list[str] = field(default_factory=list)
    refused: list[str] = field(default_factory=list)

    @property
    def unchanged(self) -> bool:
        return not self.allowed and not self.refused

    @property
    def is_extension(self) -> bool:
        return bool(self.allowed) and not self.refused

    def explain(self) -> str:
        """A message for the user: which fields changed and why a resume refuses them."""
        if self.unchanged:
            return "the campaign file is unchanged"
        lines = []
        if self.refused:
            lines.append(
                "these changes would change the meaning of earlier trials, so the campaign "
                "cannot be resumed with them (start a new campaign under another name): "
                + ", ".join(self.refused)
            )
        if self.allowed:
            lines.append("allowed with --extend: " + ", ".join(self.allowed))
        return "\n".join(lines)


def _flatten(value: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(value, dict):
        out: dict[str, Any] = {}
        for k, v in value.items():
            out.update(_flatten(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    return {prefix: value}


def compare_configs(old: CampaignConfig, new: CampaignConfig) -> ConfigDiff:
    """Classify every changed leaf field path as an allowed extension or a refused change."""
    a = _flatten(old.model_dump(mode="json"))
    b = _flatten(new.model_dump(mode="json"))
    allowed: list[str] = []
    refused: list[str] = []
    for path in sorted(set(a) | set(b)):
        if a.get(path) == b.get(path):
            continue
        ok = any(path == p or path.startswith(p + ".") for p in EXTENSION_PATHS)
        (allowed if ok else refused).append(path)
    return ConfigDiff(allowed=allowed, refused=refused)
