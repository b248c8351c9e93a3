"""The twin's prediction beside each trial's measurement (``results compare``).

Which twin: the campaign's prior (``optimiser.prior.twin``) when it has one, else the twin
behind its rig port (``sim://``, ``simavr://``), else none (hardware without a prior: no
prediction). The prediction at a trial is that twin's noise-free objective at the trial's
setting, simulated as the prior evaluates its design (orchestrator/campaign/twin_prior.py:
250 Hz over 2 + 3 cycles), and the difference is measured minus predicted, in the
objective's unit: a rig drifting away from its twin, or a wrong twin, shows as differences
that grow or sit far from zero. A prior's preset file that cannot be read (a relative path
resolved elsewhere, a file since removed) gives no prediction rather than an error.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from orchestrator.trial_state import TrialStatus


def twin_source(config: Any) -> str | None:
    """The twin that predicts a campaign's trials (a preset name or file), or None."""
    if config.optimiser.prior is not None:
        from orchestrator.campaign.twin_prior import prior_file_problem, twin_path

        return None if prior_file_problem(config) is not None else twin_path(config)
    from orchestrator.reports.compare import twin_preset

    return twin_preset(config)


def predictions(
    config: Any, trials: Sequence[Any], progress: Callable[[], None] | None = None
) -> dict[int, float] | None:
    """The twin's objective at each completed trial's setting, by slot index (None: no twin)."""
    source = twin_source(config)
    if source is None:
        return None
    from orchestrator.campaign.twin_prior import twin_objective

    value = twin_objective(config, source)
    out: dict[int, float] = {}
    for t in trials:
        if t.status != TrialStatus.COMPLETED or t.index in out:
            continue
        out[t.index] = value(float(t.frequency_hz), float(t.amplitude_deg))
        if progress is not None:
            progress()
    return out
