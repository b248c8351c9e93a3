"""All the figures of a campaign written into a folder (``tentacle results plot``).

The data comes from ``orchestrator.reports.write``, the drawing from
``orchestrator.reports.figures``, ``orchestrator.reports.modes`` (and, for a robot
campaign, ``orchestrator.reports.robot_figures``: Fig. 6 or 7); this module only
chooses the trial to show and writes each figure, leaving out (with a warning) a trial
whose stored recording is damaged.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from orchestrator.reports.figure_style import FigureOptions
    from orchestrator.store import CampaignRecord, Store

log = logging.getLogger("orchestrator.reports.write")  # where write_all has always warned


def write_all(
    store: Store,
    record: CampaignRecord,
    out: Path,
    trial_index: int | None = None,
    options: FigureOptions | None = None,
    warn: Callable[[str], None] = log.warning,
) -> list[Path]:
    """All figures of a campaign into ``out`` (created), in ``options``' format; the paths.

    A trial whose stored arrays are damaged is left out of its figures, and ``warn`` is
    told which (the other trials' figures are still drawn).
    """
    from orchestrator.config import config_from_stored
    from orchestrator.config.outcomes import is_feasible
    from orchestrator.errors import UserInputError
    from orchestrator.reports.best_by_model import best_or_none
    from orchestrator.reports.figure_style import FigureOptions
    from orchestrator.reports.figures import plot_fig5, plot_posterior, plot_trial
    from orchestrator.reports.modes import plot_modes
    from orchestrator.reports.pareto_figure import plot_pareto
    from orchestrator.reports.robot_figures import plot_robot
    from orchestrator.store.errors import DamagedRecording
    from orchestrator.store.views import best_trial

    opts = options or FigureOptions()
    config = config_from_stored(record.yaml_text, f"campaign {record.name!r} (stored)")
    trials = store.trials(record.id)
    if trial_index is not None:
        chosen = store.trial_by_index(record.id, trial_index)
        if chosen is None:
            raise UserInputError(f"--trial: campaign {record.name!r} has no trial {trial_index}")
    else:
        limits = config.constraints
        feasible = (lambda t: is_feasible(limits, t)) if limits else None
        chosen = best_trial(trials, config.objective.direction, feasible)
    out.mkdir(parents=True, exist_ok=True)
    best = best_or_none(config, trials)
    written = [plot_fig5(trials, config.f0_hz, opts.path(out, "fig5"), opts, best, config)]
    modes = plot_modes(store, trials, config, opts.path(out, "fig5d"), opts, warn)
    post = plot_posterior(trials, config, opts.path(out, "posterior"), opts, best)
    front = plot_pareto(trials, config, opts.path(out, "pareto"), opts)  # two objectives
    robot = plot_robot(trials, config, out, opts)  # Fig. 6 or 7 of a robot campaign
    shown = None
    if chosen is not None:
        path = opts.path(out, f"trial-{chosen.index}")
        try:
            shown = plot_trial(store, chosen, path, config.length_m, opts)
        except DamagedRecording as exc:
            warn(f"{exc}; its trial figure is not drawn")
    return [*written, *(p for p in (modes, post, front, robot, shown) if p is not None)]
