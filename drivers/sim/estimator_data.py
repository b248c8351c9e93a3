"""The estimator's recordings on the twin: the paper's recipe and the shipped steady triangles.

``make_datasets(material, data_dir)`` writes the training and held-out test recordings the
shipped checkpoints are trained and scored on (fixed seeds, the recipe of
``estimators.recipes``); ``twin_commit`` says which twin made them.
"""

from __future__ import annotations

import math
import subprocess
from collections.abc import Mapping
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from drivers.sim.dataset import labelled_dataset, make_training_dataset
from drivers.sim.presets import PRESETS
from drivers.sim.twin import CAMERA_FPS, Twin
from drivers.waveform import triangle
from estimators.dataset import ShapeDataset, save_dataset
from estimators.recipes import (
    ESTIMATOR_DATA_TWIN,
    MAX_SPEED_DEG_S,
    STEADY_DURATION_S,
    STEADY_RECIPES,
    STEADY_SEGMENT_MIN_S,
    TEST_DURATION_S,
    TEST_SEEDS,
    TRAIN_DURATION_S,
    TRAIN_SEEDS,
    SteadyRecipe,
    shipped_recipe_for,
)

# The generator name the shipped checkpoints record for these recordings (the module they
# were first made by); kept so that a rebuild gives the same checkpoint, bit for bit.
STEADY_GENERATOR = "orchestrator.estimator_reproduce.make_steady_dataset"
REPO_ROOT = Path(__file__).resolve().parents[2]
# The twin is drivers/sim less the two modules that use it to build the estimators.
TWIN_PATHS = (
    "drivers/sim",
    ":(exclude)drivers/sim/estimator_data.py",
    ":(exclude)drivers/sim/estimator_sweep.py",
)


def shipped_recipe(material: str) -> dict[str, Any]:
    """The shipped training recipe for a material preset (its window sized to the preset's f0)."""
    return shipped_recipe_for(PRESETS[material].f0_hz)


def twin_commit() -> dict[str, Any]:
    """The last git commit that touched the twin (TWIN_PATHS), and whether it has local edits."""
    root = REPO_ROOT
    try:
        commit = subprocess.run(
            ["git", "log", "-1", "--format=%H", "--", *TWIN_PATHS],
            cwd=root,
            capture_output=True,
            text=True,
            check=True,
            timeout=10,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--", *TWIN_PATHS],
            cwd=root,
            capture_output=True,
            text=True,
            check=True,
            timeout=10,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return {"twin_commit": "unknown", "twin_dirty": None}
    return {"twin_commit": commit or "unknown", "twin_dirty": bool(dirty)}


def steady_command(
    f0_hz: float,
    duration_s: float,
    sample_rate_hz: float,
    rng: np.random.Generator,
    ratio_range: tuple[float, float] = STEADY_RECIPES[0].ratio_range,
    amplitude_range_deg: tuple[float, float] = STEADY_RECIPES[0].amplitude_range_deg,
    max_speed_deg_s: float = MAX_SPEED_DEG_S,
) -> tuple[NDArray[np.float64], list[tuple[float, float]]]:
    """Back-to-back steady triangles (whole cycles each, so the path is continuous).

    Returns the commanded angle per sample (rad) and the (frequency Hz, amplitude rad) of
    each segment: f/f0 uniform in ``ratio_range``, then the amplitude uniform in
    ``amplitude_range_deg`` cut to what ``max_speed_deg_s`` allows at that frequency
    (4*A*f); a frequency that leaves no amplitude is drawn again.
    """
    n = round(duration_s * sample_rate_hz)
    out = np.zeros(n)
    settings: list[tuple[float, float]] = []
    i = 0
    while i < n:
        f = float(rng.uniform(*ratio_range)) * f0_hz
        top = min(amplitude_range_deg[1], max_speed_deg_s / (4.0 * f))
        if top <= amplitude_range_deg[0]:
            continue
        a = math.radians(float(rng.uniform(amplitude_range_deg[0], top)))
        cycles = max(8, math.ceil(STEADY_SEGMENT_MIN_S * f))
        m = min(n - i, round(cycles / f * sample_rate_hz))
        out[i : i + m] = a * triangle(f * np.arange(m) / sample_rate_hz)
        settings.append((f, a))
        i += m
    return out, settings


def make_steady_dataset(
    material: str,
    duration_s: float,
    seed: int,
    sample_rate_hz: float = 1000.0,
    recipe: SteadyRecipe = STEADY_RECIPES[0],
    *,
    twin_overrides: Mapping[str, float] | None = None,
) -> ShapeDataset:
    """A recording of steady triangles on the ``material`` twin (seed ``seed``) drawn by
    ``recipe``, labelled at 60 fps the way drivers.sim.dataset labels the paper's recipe;
    ``twin_overrides`` replace preset fields, as in ``make_training_dataset``."""
    if not (math.isfinite(duration_s) and duration_s >= 4.0):
        raise ValueError(f"duration_s must be a finite duration >= 4 s, got {duration_s!r}")
    rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(7,)))
    twin = Twin.from_preset(material, seed=int(seed), **dict(twin_overrides or {}))
    command, settings = steady_command(
        twin.params.f0_hz,
        duration_s,
        sample_rate_hz,
        rng,
        recipe.ratio_range,
        recipe.amplitude_range_deg,
    )
    return labelled_dataset(
        twin,
        command,
        sample_rate_hz,
        camera_fps=CAMERA_FPS,
        trial_index=0,
        provenance={
            "generator": STEADY_GENERATOR,
            "kind": "train-steady",
            "material": material,
            "seed": int(seed),
            "duration_s": float(duration_s),
            "recipe": {
                "name": recipe.name,
                "ratio_range": list(recipe.ratio_range),
                "amplitude_range_deg": list(recipe.amplitude_range_deg),
                "max_speed_deg_s": MAX_SPEED_DEG_S,
                "segment_min_s": STEADY_SEGMENT_MIN_S,
                "n_segments": len(settings),
            },
            "twin_params": asdict(twin.params),
        },
    )


def make_datasets(material: str, data_dir: Path) -> tuple[list[ShapeDataset], list[ShapeDataset]]:
    """The twin's training and test recordings for ``material``, also written to data_dir."""
    data_dir.mkdir(parents=True, exist_ok=True)
    train: list[ShapeDataset] = []
    test: list[ShapeDataset] = []
    for seeds, duration, out, kind in (
        (TRAIN_SEEDS, TRAIN_DURATION_S, train, "train"),
        (TEST_SEEDS, TEST_DURATION_S, test, "test"),
    ):
        for seed in seeds:
            ds = make_training_dataset(
                material, duration, seed, kind=kind, twin_overrides=ESTIMATOR_DATA_TWIN
            )
            save_dataset(ds, data_dir / f"{material}-{kind}-seed{seed}.npz")
            out.append(ds)
    for recipe in STEADY_RECIPES:
        for seed in recipe.seeds:
            ds = make_steady_dataset(
                material,
                STEADY_DURATION_S,
                seed,
                recipe=recipe,
                twin_overrides=ESTIMATOR_DATA_TWIN,
            )
            save_dataset(ds, data_dir / f"{material}-train-steady-{recipe.name}-seed{seed}.npz")
            train.append(ds)
    return train, test
