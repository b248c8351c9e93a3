"""The twin's prediction of each trial for the campaign page's best-so-far plot.

The same prediction as ``results compare`` (orchestrator/reports/twin_prediction.py): the
campaign's prior twin, else the twin behind its ``sim://``/``simavr://`` port, else none.
Each (campaign, trial) is simulated once and kept, so a page polling a running campaign
pays only for its new trials (about 0.1 s each, 1 s below 0.5 Hz).
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from typing import Any

from orchestrator.store.records import TrialRecord
from orchestrator.trial_state import TrialStatus


class TwinSeries:
    """Per campaign: the twin's predicted objective and measured minus predicted, by trial."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._values: dict[tuple[int, int], float] = {}
        self._models: dict[int, Any] = {}

    def get(
        self, campaign_id: int, trials: Sequence[TrialRecord], config: Any, scale: float
    ) -> dict[str, Any] | None:
        """``{"source", "index", "prediction", "difference"}`` in the display unit (``scale``
        from SI), completed trials in index order; None without a twin."""
        if config is None:
            return None
        from orchestrator.reports.twin_prediction import twin_source

        source = twin_source(config)
        if source is None:
            return None
        done = sorted(
            (t for t in trials if t.status == TrialStatus.COMPLETED and t.objective is not None),
            key=lambda t: (t.index, t.attempt),
        )
        with self._lock:
            if campaign_id not in self._models:
                from orchestrator.campaign.twin_prior import twin_objective

                self._models[campaign_id] = twin_objective(config, source)
            value = self._models[campaign_id]
            out: dict[str, Any] = {
                "source": source,
                "index": [],
                "prediction": [],
                "difference": [],
            }
            for t in done:
                key = (campaign_id, t.index)
                if key not in self._values:
                    self._values[key] = value(float(t.frequency_hz), float(t.amplitude_deg))
                predicted = self._values[key]
                out["index"].append(t.index)
                out["prediction"].append(predicted * scale)
                out["difference"].append((float(t.objective) - predicted) * scale)  # type: ignore[arg-type]
        return out
