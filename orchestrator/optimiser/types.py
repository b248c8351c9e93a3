"""The optimiser's value types: what goes in (:class:`Observation`), what comes out
(:class:`Proposal`) and the end of a finite plan (:class:`SearchExhausted`).

Torch-free on purpose, so the runner, the store and type annotations can use them without
loading BoTorch; ``orchestrator.optimiser.proposer`` re-exports them as before.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import asdict, dataclass, field, fields
from typing import Any, Literal

from orchestrator.optimiser.space import Setting
from orchestrator.trial_state import FINAL_VALUES, TrialStatus

# An observation is of a closed trial: one of trial_state's final statuses.
Status = Literal[
    TrialStatus.COMPLETED, TrialStatus.FAILED, TrialStatus.ABANDONED, TrialStatus.INTERRUPTED
]
STATUSES: tuple[str, ...] = FINAL_VALUES
Phase = Literal["initial", "model", "grid", "random", "cross_check", "enqueued"]


class SearchExhausted(Exception):
    """Every setting of a finite plan (a grid) has been tried: there is nothing to propose."""


@dataclass(frozen=True)
class Observation:
    """One trial as the optimiser sees it (Hz, degrees, the objective value, its status)."""

    frequency_hz: float
    amplitude_deg: float
    value: float | None = None
    status: Status = TrialStatus.COMPLETED
    duration_s: float | None = None
    # The rig (its worker's name) that measured it; read only by a proposer whose model
    # takes the rig as an input (``Proposer(rig_input=True)``, campaign ``rigs.differ``).
    rig: str | None = None
    # Every modelled outcome (SI) of a campaign with several objectives or constraints: the
    # objectives in the file's order, then each constrained metric; read only by the outcome
    # proposer (orchestrator/optimiser/outcome_proposer.py). ``value`` is the first objective.
    outcomes: tuple[float, ...] | None = None
    # The wave's own parameters of a search over the wave (wave_space.py); None otherwise.
    offset_deg: float | None = None
    shape: str | None = None
    rise_fraction: float | None = None

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"Observation.status must be one of {STATUSES}, got {self.status!r}")
        for name in ("frequency_hz", "amplitude_deg"):
            v = getattr(self, name)
            if not isinstance(v, numbers.Real) or not math.isfinite(v):
                raise ValueError(f"Observation.{name} must be a finite number, got {v!r}")
        if self.status == TrialStatus.COMPLETED and (
            self.value is None or not math.isfinite(self.value)
        ):
            raise ValueError(
                f"Observation.value must be a finite number for a completed trial, "
                f"got {self.value!r} (record the trial as failed instead)"
            )
        if self.outcomes is not None and not all(math.isfinite(v) for v in self.outcomes):
            raise ValueError(f"Observation.outcomes must be finite numbers, got {self.outcomes!r}")
        if self.duration_s is not None and not (
            math.isfinite(self.duration_s) and self.duration_s > 0
        ):
            raise ValueError(f"Observation.duration_s must be > 0 s, got {self.duration_s!r}")

    @property
    def setting(self) -> Setting:
        return Setting(
            self.frequency_hz, self.amplitude_deg, self.offset_deg, self.shape, self.rise_fraction
        )


@dataclass(frozen=True)
class Proposal:
    """The next setting and how it was chosen (everything JSON-able for the store)."""

    setting: Setting
    phase: Phase
    acquisition: str
    acquisition_value: float | None = None
    posterior_mean: float | None = None
    posterior_std: float | None = None
    overexploit_retries: int = 0
    fit_seconds: float = 0.0
    generation_seconds: float = 0.0
    hyperparameters: dict[str, Any] = field(default_factory=dict)
    n_observations: int = 0  # completed trials the proposal was based on
    seed: int = 0

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["setting"] = {
            "frequency_hz": self.setting.frequency_hz,
            "amplitude_deg": self.setting.amplitude_deg,
            **self.setting.wave_fields(),  # none for an (f, A) setting: its dict as before
        }
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Proposal:
        """Rebuild a stored proposal; keys this version does not know are ignored."""
        s = d.get("setting")
        if not isinstance(s, dict) or "frequency_hz" not in s or "amplitude_deg" not in s:
            raise ValueError(
                f"proposal.setting must hold frequency_hz and amplitude_deg, got {s!r}"
            )
        if "phase" not in d or "acquisition" not in d:
            raise ValueError("a stored proposal needs 'phase' and 'acquisition'")
        known = {f.name for f in fields(cls)} - {"setting"}
        rest = {k: v for k, v in d.items() if k in known}
        wave = {k: s[k] for k in ("offset_deg", "shape", "rise_fraction") if k in s}
        return cls(setting=Setting(s["frequency_hz"], s["amplitude_deg"], **wave), **rest)

    def decision(self) -> dict[str, Any]:
        """The part that must be identical on resume (everything but the timings)."""
        d = self.to_dict()
        d.pop("fit_seconds")
        d.pop("generation_seconds")
        return d
