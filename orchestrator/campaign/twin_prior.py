"""The twin of ``optimiser.prior`` evaluated for a campaign: its design and its objective.

The design is the first ``points`` feasible settings of a scrambled Sobol sequence over the
campaign's search space (orchestrator/optimiser/design.py), seeded from the campaign's
``optimiser.seed`` and a fixed stream, so a run and its resume lay out the same design. The
twin's value at each is its noise-free objective (``Twin.true_metrics``, no random numbers)
under the campaign's objective and TWI definition, simulated at ``SAMPLE_RATE_HZ`` over
``WARMUP_CYCLES`` + ``MEASURED_CYCLES`` cycles: about 0.1 s a setting (1 s below 0.5 Hz),
within 0.5 % of the TWI at 1 kHz over the paper's space (checked at 8 settings). The
protocol's offset is not applied (the twin is centred). Computed when the campaign's
proposer is built (each run and resume), from the preset file as it is then: a file changed
between run and resume changes the proposals after it; each proposal's
``hyperparameters["prior"]["digest"]`` fingerprints the values it used.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from orchestrator.config import CampaignConfig

if TYPE_CHECKING:
    from orchestrator.optimiser import SearchSpace
    from orchestrator.optimiser.task_prior import TaskPrior

SAMPLE_RATE_HZ = 250.0
WARMUP_CYCLES = 2
MEASURED_CYCLES = 3
# The design's Sobol stream, apart from the initial design's (which uses the seed itself).
DESIGN_STREAM = 31


def twin_path(config: CampaignConfig) -> str:
    """The prior's twin: a shipped preset name, or its file resolved against the campaign's."""
    from drivers.sim.preset_file import is_preset_file

    assert config.optimiser.prior is not None
    name = config.optimiser.prior.twin
    if not is_preset_file(name):
        return name
    path = Path(name)
    if not path.is_absolute() and config.source is not None:
        path = config.source.resolve().parent / path
    return str(path)


def objective_key(config: CampaignConfig) -> str:
    """The key of ``Twin.true_metrics`` that is the campaign's objective."""
    from drivers.sim.twin_metrics import twi_key

    metric = config.objective.metric
    if metric == "twi":
        return twi_key(config.twi.field, config.twi.frame, "affine")
    return {"tip_deflection": "tip_deflection", "thrust": "thrust_mean"}[metric]


def prior_file_problem(config: CampaignConfig) -> str | None:
    """What is wrong with the prior's preset file (None: readable, or no prior)."""
    if config.optimiser.prior is None:
        return None
    from drivers.sim.preset_file import PresetFileError, preset_params

    try:
        preset_params(twin_path(config))
    except (PresetFileError, ValueError) as exc:
        return str(exc)
    return None


def design(config: CampaignConfig, space: SearchSpace) -> list[tuple[float, float]]:
    """The prior's settings (Hz, deg): the first ``points`` feasible Sobol points."""
    from orchestrator.optimiser.design import design_candidates

    assert config.optimiser.prior is not None
    seed = int(np.random.SeedSequence([config.optimiser.seed, DESIGN_STREAM]).generate_state(1)[0])
    out: list[tuple[float, float]] = []
    for s in design_candidates(space, seed):
        if len(out) == config.optimiser.prior.points:
            break
        out.append((s.frequency_hz, s.amplitude_deg))
    return out


def twin_objective(
    config: CampaignConfig, preset: str | None = None
) -> Callable[[float, float], float]:
    """The prior twin's (or ``preset``'s) noise-free objective at (Hz, deg), as the prior
    evaluates it."""
    from drivers.sim.twin import Twin

    twin = Twin.from_preset(preset if preset is not None else twin_path(config))
    key = objective_key(config)

    def value(f_hz: float, a_deg: float) -> float:
        m = twin.true_metrics(
            f_hz,
            math.radians(a_deg),
            warmup_cycles=WARMUP_CYCLES,
            measured_cycles=MEASURED_CYCLES,
            sample_rate_hz=SAMPLE_RATE_HZ,
        )
        return float(m[key])

    return value


def build_prior(config: CampaignConfig, space: SearchSpace) -> TaskPrior | None:
    """The campaign's twin prior (its design evaluated on the twin), or None without one."""
    prior = config.optimiser.prior
    if prior is None:
        return None
    from orchestrator.optimiser.task_prior import TaskPrior

    points = design(config, space)
    value = twin_objective(config)
    values = np.array([value(f, a) for f, a in points], dtype=np.float64)
    x_unit = space.to_unit(np.array(points, dtype=np.float64).reshape(-1, 2))
    return TaskPrior(
        name=prior.twin,
        x_unit=np.asarray(x_unit, dtype=np.float64),
        values=values,
        min_correlation=prior.min_correlation,
        digest=hashlib.sha256(values.tobytes()).hexdigest()[:16],
    )
