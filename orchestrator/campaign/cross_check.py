"""Cross-checks: a worker re-measures, on its own rig, a setting another rig measured.

With ``rigs.cross_check_every: N`` (N > 0) every N-th new slot a worker claims is a
re-measurement instead of a proposal: of the best completed setting (by the objective) that
another rig measured and this one has not. When there is none yet, the worker proposes as
usual and its next new slot is due again, so a missed cross-check is made up as soon as
there is something to check. The pairs are what ``tentacle results rigs`` compares
(orchestrator/reports/rig_agreement.py).

Everything is decided from the stored trials (the claim's transaction), never from what a
worker remembers, so a restarted worker goes on with the same count. Only the worker path
(orchestrator/campaign/worker_choice.py) calls this: the single-rig runner never cross-checks.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from orchestrator.campaign.slots import objective_value
from orchestrator.trial_state import EXPECTING_DATA, TrialStatus

if TYPE_CHECKING:
    from orchestrator.config import CampaignConfig
    from orchestrator.optimiser import SearchSpace
    from orchestrator.store.records import TrialRecord

PHASE = "cross_check"  # the proposal phase of a cross-check slot (optimiser.types.Phase)


def due(config: CampaignConfig, trials: Sequence[TrialRecord], worker: str | None) -> bool:
    """Whether ``worker``'s next new slot is a cross-check: ``N - 1`` of its own new slots
    (first attempts) were proposals since its last cross-check."""
    every = config.rigs.cross_check_every
    if every <= 0 or worker is None:
        return False
    since = 0
    for t in trials:  # index, attempt order
        if t.attempt != 1 or t.worker != worker:
            continue
        since = 0 if (t.proposal or {}).get("phase") == PHASE else since + 1
    return since >= every - 1


def target(
    config: CampaignConfig,
    space: SearchSpace,
    trials: Sequence[TrialRecord],
    worker: str,
) -> TrialRecord | None:
    """The best completed trial another (named) rig measured at a setting this rig has not
    measured to completion; None when there is none."""
    from orchestrator.optimiser import Setting
    from orchestrator.optimiser.design import same_setting

    mine = [
        Setting(t.frequency_hz, t.amplitude_deg)
        for t in trials
        if t.worker == worker and t.status in EXPECTING_DATA
    ]
    sign = 1.0 if config.objective.direction == "maximize" else -1.0
    best: tuple[float, TrialRecord] | None = None
    for t in trials:
        if t.status != TrialStatus.COMPLETED or t.worker is None or t.worker == worker:
            continue
        value = objective_value(config, t)
        if value is None or not math.isfinite(value):
            continue
        here = Setting(t.frequency_hz, t.amplitude_deg)
        if any(same_setting(space, here, m) for m in mine):
            continue
        if best is None or sign * value > sign * best[0]:
            best = (value, t)
    return None if best is None else best[1]


def proposal(config: CampaignConfig, checked: TrialRecord, n_observations: int) -> dict[str, Any]:
    """The stored proposal of a cross-check slot (``optimiser.types.Proposal`` fields, plus
    ``cross_check``: which trial it re-measures)."""
    return {
        "setting": {
            "frequency_hz": checked.frequency_hz,
            "amplitude_deg": checked.amplitude_deg,
        },
        "phase": PHASE,
        "acquisition": PHASE,
        "n_observations": n_observations,
        "seed": config.optimiser.seed,
        "cross_check": {
            "trial_id": checked.id,
            "index": checked.index,
            "worker": checked.worker,
            "objective": objective_value(config, checked),
        },
    }
