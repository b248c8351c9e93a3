"""How the shipped checkpoints are trained: the optimiser settings and the data's recipe.

The paper trains on one 100 s recording of its recipe. The shipped checkpoints add steady
triangles (the campaigns' motion) over the rig's whole operating range, weighted to where
the TWI is most sensitive to shape error, and train longer with Adam (docs/estimator.md,
"How the shipped recipe and data were found"). The recordings themselves are made on the
twin by ``drivers/sim/estimator_data.py``; this module is the recipe only (plain data).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

MATERIAL_NAMES = ("dragonskin", "ecoflex")
# Fixed seeds: training and test recordings never share one.
TRAIN_SEEDS = (101, 102, 103)
TEST_SEEDS = (201, 202)
TRAIN_DURATION_S = 100.0  # the paper's training run
STEADY_DURATION_S = 100.0
TEST_DURATION_S = 40.0  # the paper's test run
MAX_SPEED_DEG_S = 720.0  # 4*A*f of the example campaigns' rig limits
# The estimator's recordings (training and Table I's test) come from twins whose offset drift
# is a bare Ornstein-Uhlenbeck process, rougher on the scale of seconds than the preset's
# thermal drift: a margin for a real sensor whose drift spectrum nobody has measured yet.
# Training on the thermal drift instead was measured no better (docs/estimator.md, "The
# slowest corner and the sensors' drift").
ESTIMATOR_DATA_TWIN: dict[str, float] = {"pressure_drift_smoothing_s": 0.0}
STEADY_SEGMENT_MIN_S = 4.0  # each setting lasts at least this long and 8 whole cycles


@dataclass(frozen=True)
class SteadyRecipe:
    """Back-to-back steady triangles with (f/f0, amplitude) drawn uniformly over a region
    (and under MAX_SPEED_DEG_S), one 100 s recording per seed."""

    name: str
    ratio_range: tuple[float, float]
    amplitude_range_deg: tuple[float, float]
    seeds: tuple[int, ...]


STEADY_RECIPES = (
    # the campaigns' search space (f/f0 0.1-1.5 x 5-30 deg)
    SteadyRecipe("campaign", (0.1, 1.5), (5.0, 30.0), (301, 302, 303)),
    # near and above resonance, where the TWI is most sensitive to shape error
    SteadyRecipe("resonance", (0.8, 1.6), (5.0, 32.0), (401, 402, 403, 404, 405, 406)),
    # slow waves: periods longer than the 2 s window
    SteadyRecipe("slow", (0.08, 0.4), (5.0, 32.0), (501, 502, 503, 504, 505, 506)),
    # fast waves up to the static sweep's 7 Hz (2.2 f0 on Dragon Skin) within the speed limit
    SteadyRecipe("fast", (1.4, 2.3), (5.0, 25.0), (601, 602, 603)),
)
# The optimiser settings of the shipped checkpoints (the network is the paper's).
SHIPPED_RECIPE: dict[str, Any] = {
    "optimizer": "adam",
    "learning_rate": 3e-3,
    "batch_size": 32,
    "epochs": 60,
    "grad_clip": 1.0,
    "window_steps": 400,  # 4 s; the shipped files size it per material (shipped_recipe_for)
    "train_hop_steps": 20,
}
SLOWEST_RATIO = 0.1  # the campaigns' lowest f/f0
WINDOW_CYCLES = 1.25  # a training window spans at least this many cycles of the slowest wave
ESTIMATOR_RATE_HZ = 100.0  # the estimator clock (TrainingConfig.estimator_rate_hz)


def shipped_recipe_for(f0_hz: float) -> dict[str, Any]:
    """SHIPPED_RECIPE with the window sized to a tentacle of natural frequency ``f0_hz``.

    At least WINDOW_CYCLES cycles of its slowest campaign wave (f/f0 = SLOWEST_RATIO), in
    whole 100-step blocks, and a stride of a twentieth of it (400 / 20 steps on Dragon Skin,
    500 / 25 on Ecoflex).
    """
    period_steps = ESTIMATOR_RATE_HZ / (SLOWEST_RATIO * f0_hz)
    window = 100 * math.ceil(WINDOW_CYCLES * period_steps / 100)
    return {**SHIPPED_RECIPE, "window_steps": window, "train_hop_steps": window // 20}
