"""Rebuild a shipped estimator from seeded twin data: datasets, training, Table I.

``tentacle estimator reproduce --material dragonskin --model affine`` (or ``make
estimators`` for all four) writes the twin's training and held-out test recordings with fixed
seeds, trains with the shipped recipe (``shipped_recipe``), scores Table I on the test
recordings and the TWI/tip-deflection sweep on the campaigns' twin, and freezes the
checkpoint with all of that, and the twin's git commit, in its metadata. It lives in
``orchestrator`` because it joins ``drivers`` (the twin) and ``estimators``, which must not
import each other.
"""

from __future__ import annotations

import math
import statistics
import subprocess
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

MATERIAL_NAMES = ("dragonskin", "ecoflex")
# Fixed seeds: training and test recordings never share one.
# The paper trains on one 100 s recording of its recipe. The shipped checkpoints add steady
# triangles (the campaigns' motion) over the rig's whole operating range, weighted to where
# the TWI is most sensitive to shape error, and train longer with Adam (docs/estimator.md,
# "How the shipped recipe and data were found").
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
    "window_steps": 400,  # 4 s; the shipped files size it per material (shipped_recipe)
    "train_hop_steps": 20,
}
SLOWEST_RATIO = 0.1  # the campaigns' lowest f/f0
WINDOW_CYCLES = 1.25  # a training window spans at least this many cycles of the slowest wave


def shipped_recipe(material: str) -> dict[str, Any]:
    """SHIPPED_RECIPE with the window sized to the preset: at least WINDOW_CYCLES cycles of
    its slowest campaign wave (f/f0 = SLOWEST_RATIO), in whole 100-step blocks, and a stride
    of a twentieth of it (400 / 20 steps on Dragon Skin, 500 / 25 on Ecoflex)."""
    from drivers.sim.presets import PRESETS

    rate = 100.0  # the estimator clock (TrainingConfig.estimator_rate_hz)
    period_steps = rate / (SLOWEST_RATIO * PRESETS[material].f0_hz)
    window = 100 * math.ceil(WINDOW_CYCLES * period_steps / 100)
    return {**SHIPPED_RECIPE, "window_steps": window, "train_hop_steps": window // 20}


SWEEP_SEED = 1  # the twin the example campaigns run on (sim://<material>?seed=1)
# f/f0 across the campaigns' search space (0.1-1.5) at their amplitudes, and the static
# sweep's 20 deg up to its 7 Hz.
SWEEP_RATIOS = (0.1, 0.15, 0.25, 0.4, 0.6, 0.8, 1.0, 1.15, 1.3, 1.5)
SWEEP_AMPLITUDES_DEG = (10.0, 20.0, 30.0)
SWEEP_FAST = ((1.75, 20.0), (2.0, 20.0), (2.2, 20.0))
TWI_TOLERANCE = 0.05
TIP_DEFLECTION_TOLERANCE = 0.05  # relative


def twin_commit() -> dict[str, Any]:
    """The last git commit that touched drivers/sim, and whether it has local edits."""
    root = Path(__file__).resolve().parent.parent
    try:
        commit = subprocess.run(
            ["git", "log", "-1", "--format=%H", "--", "drivers/sim"],
            cwd=root,
            capture_output=True,
            text=True,
            check=True,
            timeout=10,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--", "drivers/sim"],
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
    rng: Any,
    ratio_range: tuple[float, float] = STEADY_RECIPES[0].ratio_range,
    amplitude_range_deg: tuple[float, float] = STEADY_RECIPES[0].amplitude_range_deg,
    max_speed_deg_s: float = MAX_SPEED_DEG_S,
) -> tuple[Any, list[tuple[float, float]]]:
    """Back-to-back steady triangles (whole cycles each, so the path is continuous).

    Returns the commanded angle per sample (rad) and the (frequency Hz, amplitude rad) of
    each segment: f/f0 uniform in ``ratio_range``, then the amplitude uniform in
    ``amplitude_range_deg`` cut to what ``max_speed_deg_s`` allows at that frequency
    (4*A*f); a frequency that leaves no amplitude is drawn again.
    """
    import numpy as np

    from drivers.waveform import triangle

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
) -> Any:
    """A recording of steady triangles on the ``material`` twin (seed ``seed``) drawn by
    ``recipe``, labelled at 60 fps the way drivers.sim.dataset labels the paper's recipe;
    ``twin_overrides`` replace preset fields, as in ``make_training_dataset``."""
    import numpy as np

    from drivers.sim.dataset import labelled_dataset
    from drivers.sim.twin import CAMERA_FPS, Twin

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
            "generator": "orchestrator.estimator_reproduce.make_steady_dataset",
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


def make_datasets(material: str, data_dir: Path) -> tuple[list[Any], list[Any]]:
    """The twin's training and test recordings for ``material``, also written to data_dir."""
    from drivers.sim.dataset import make_training_dataset
    from estimators.dataset import save_dataset

    data_dir.mkdir(parents=True, exist_ok=True)
    train, test = [], []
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


def score_setting(
    estimator: Any,
    twin: Any,
    ratio: float,
    amplitude_deg: float,
    trial_index: int,
    warmup_cycles: int = 2,
    measured_cycles: int = 10,
    sample_rate_hz: float = 1000.0,
) -> dict[str, Any]:
    """One triangular trial (f/f0 ``ratio``, ``amplitude_deg``) on ``twin``, recorded as the
    rig would (ADC counts through the calibration), estimated, scored with
    ``estimators.metrics.score_trial`` and compared with the twin's truth (same frame and
    shape source: the project's default)."""
    from drivers.waveform import Waveform
    from estimators.metrics import score_trial

    wave = Waveform(
        frequency_hz=ratio * twin.params.f0_hz,
        amplitude_rad=math.radians(amplitude_deg),
        warmup_cycles=warmup_cycles,
        measured_cycles=measured_cycles,
    )
    run = twin.run_waveform(wave, sample_rate_hz, trial_index=trial_index)
    rec = twin.recording_of(run)
    shape = estimator.estimate(rec)
    scores = score_trial(
        shape, rec.t_s, rec.thrust_n, wave.frequency_hz, wave.warmup_cycles, wave.measured_cycles
    )
    true_tip = run.truth.tip_deflection_rad
    return {
        "ratio": ratio,
        "amplitude_deg": amplitude_deg,
        "twi_est": scores.twi,
        "twi_true": run.truth.twi,
        "twi_error": abs(scores.twi - run.truth.twi),
        "tip_deflection_est_rad": scores.tip_deflection_rad,
        "tip_deflection_true_rad": true_tip,
        "tip_deflection_rel_error": abs(scores.tip_deflection_rad - true_tip) / true_tip,
        "out_of_distribution": shape.out_of_distribution,
    }


def sweep_check(
    estimator: Any,
    material: str,
    ratios: tuple[float, ...] = SWEEP_RATIOS,
    amplitudes_deg: tuple[float, ...] = SWEEP_AMPLITUDES_DEG,
    extra: tuple[tuple[float, float], ...] = SWEEP_FAST,
    seed: int = SWEEP_SEED,
    warmup_cycles: int = 2,
    measured_cycles: int = 10,
    sample_rate_hz: float = 1000.0,
) -> dict[str, Any]:
    """TWI and tip deflection from the estimated shape against the twin's truth.

    Each setting is one trial (``score_setting``) with the example campaigns' protocol (2
    warm-up and 10 measured cycles) on the campaigns' twin, trial index = setting number.
    """
    from drivers.sim.twin import Twin

    twin = Twin.from_preset(material, seed=seed)
    settings = [(r, a) for a in amplitudes_deg for r in ratios] + list(extra)
    rows = [
        score_setting(
            estimator, twin, ratio, amp, trial, warmup_cycles, measured_cycles, sample_rate_hz
        )
        for trial, (ratio, amp) in enumerate(settings)
    ]
    twi_err = [r["twi_error"] for r in rows]
    tip_err = [r["tip_deflection_rel_error"] for r in rows]
    from estimators.metrics import DEFAULT_FIELD, DEFAULT_FRAME

    return {
        "twi_field": DEFAULT_FIELD,
        "twi_frame": DEFAULT_FRAME,
        "twin_seed": seed,
        "twin_drift_smoothing_s": twin.params.pressure_drift_smoothing_s,
        "sample_rate_hz": sample_rate_hz,
        "warmup_cycles": warmup_cycles,
        "measured_cycles": measured_cycles,
        "rows": rows,
        "twi_error_max": max(twi_err),
        "twi_error_mean": sum(twi_err) / len(twi_err),
        "tip_deflection_rel_error_max": max(tip_err),
        "tip_deflection_rel_error_mean": sum(tip_err) / len(tip_err),
        "within_tolerance": sum(
            e <= TWI_TOLERANCE and t <= TIP_DEFLECTION_TOLERANCE
            for e, t in zip(twi_err, tip_err, strict=True)
        ),
        "n_settings": len(rows),
    }


# The slowest sweep settings, where the tip deflection is set by the ringing after each
# reversal and the sensors' drift moves it from trial to trial (docs/estimator.md, "The
# slowest corner and the sensors' drift"); and twins with one sensor nuisance changed: the
# bare OU drift of the estimator's data (and of the twin before the thermal lag), or one
# nuisance switched off.
NOISE_FLOOR_SETTINGS = tuple((r, a) for r in (0.1, 0.15) for a in SWEEP_AMPLITUDES_DEG)
NOISE_FLOOR_TRIALS = tuple(range(100, 112))  # trial streams the sweep (0-32) does not use
NOISE_FLOOR_VARIANTS: dict[str, dict[str, float]] = {
    "bare OU drift": dict(ESTIMATOR_DATA_TWIN),
    "no drift": {"pressure_drift_kpa": 0.0},
    "no white noise": {"pressure_noise_kpa": 0.0},
    "no out-of-plane": {"out_of_plane_fraction": 0.0, "out_of_plane_curvature_per_m": 0.0},
}


def noise_floor_study(
    estimator: Any,
    material: str,
    settings: tuple[tuple[float, float], ...] = NOISE_FLOOR_SETTINGS,
    trials: tuple[int, ...] = NOISE_FLOOR_TRIALS,
    variants: dict[str, dict[str, float]] = NOISE_FLOOR_VARIANTS,
    variant_setting: tuple[float, float] = (0.1, 10.0),
) -> list[dict[str, Any]]:
    """The signed tip-deflection error (percent) over many trials of each setting on the
    campaigns' twin, and at ``variant_setting`` on twins with one sensor nuisance removed.
    One row per (twin, setting): mean, sample standard deviation, worst, trials within
    the 5% goal, and the errors themselves."""
    from drivers.sim.twin import Twin

    cases = [("twin as shipped", {}, s) for s in settings]
    cases += [(name, overrides, variant_setting) for name, overrides in variants.items()]
    rows = []
    for name, overrides, (ratio, amp) in cases:
        twin = Twin.from_preset(material, seed=SWEEP_SEED, **overrides)
        errors = []
        for trial in trials:
            row = score_setting(estimator, twin, ratio, amp, trial)
            est, true = row["tip_deflection_est_rad"], row["tip_deflection_true_rad"]
            errors.append(100.0 * (est - true) / true)
        mean = statistics.fmean(errors)
        sd = statistics.stdev(errors) if len(errors) > 1 else 0.0
        rows.append(
            {
                "twin": name,
                "ratio": ratio,
                "amplitude_deg": amp,
                "mean_pct": mean,
                "sd_pct": sd,
                "worst_pct": max(errors, key=abs),
                "within_goal": sum(abs(e) <= 100 * TIP_DEFLECTION_TOLERANCE for e in errors),
                "n_trials": len(errors),
                "errors_pct": errors,
            }
        )
    return rows


def noise_floor_markdown(material: str, frozen_dir: Path | None = None) -> str:
    """``noise_floor_study`` of the shipped affine estimator as a markdown table."""
    from estimators.estimator import FROZEN_DIR, FrozenEstimator

    est = FrozenEstimator.load((frozen_dir or FROZEN_DIR) / f"{material}-affine.safetensors")
    lines = [
        f"**{material}-affine**, tip-deflection error over trials "
        f"{NOISE_FLOOR_TRIALS[0]}-{NOISE_FLOOR_TRIALS[-1]} (twin seed {SWEEP_SEED})",
        "",
        "| twin | f/f0 | A [deg] | mean | sd | worst | within 5% |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in noise_floor_study(est, material):
        lines.append(
            f"| {r['twin']} | {r['ratio']:g} | {r['amplitude_deg']:.0f} | "
            f"{r['mean_pct']:+.1f}% | {r['sd_pct']:.1f}% | {r['worst_pct']:+.1f}% | "
            f"{r['within_goal']} of {r['n_trials']} |"
        )
    return "\n".join(lines) + "\n"


def reproduce(
    material: str,
    model: str,
    out_dir: Path,
    data_dir: Path,
    *,
    progress: bool = True,
    config_overrides: dict[str, Any] | None = None,
    with_sweep: bool = True,
) -> dict[str, Any]:
    """Datasets, training, Table I, checkpoint. Returns a summary (also in the checkpoint)."""
    from estimators.evaluation import table_one
    from estimators.training import TrainingConfig, train_estimator

    train, test = make_datasets(material, data_dir)
    config = TrainingConfig(model=model, **{**shipped_recipe(material), **(config_overrides or {})})
    provenance = {
        **twin_commit(),
        "train_seeds": list(TRAIN_SEEDS),
        "steady_seeds": {r.name: list(r.seeds) for r in STEADY_RECIPES},
        "test_seeds": list(TEST_SEEDS),
        "data_twin_overrides": dict(ESTIMATOR_DATA_TWIN),
        "command": f"tentacle estimator reproduce --material {material} --model {model}",
    }
    result = train_estimator(train, config, progress=progress, provenance=provenance)
    row = table_one(result.estimator, test).to_dict()
    sweep = sweep_check(result.estimator, material) if with_sweep else None
    est = result.estimator.with_training_info(
        {
            "test_table": row,
            "test_datasets": [d.content_hash() for d in test],
            **({"sweep_check": sweep} if sweep is not None else {}),
        }
    )
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{material}-{model}.safetensors"
    digest = est.save(path)
    return {
        "checkpoint": str(path),
        "content_hash": digest,
        "size_bytes": path.stat().st_size,
        "final_loss": result.epoch_losses[-1],
        "table": row,
        **({"sweep": {k: v for k, v in sweep.items() if k != "rows"}} if sweep else {}),
        **provenance,
    }


def refresh_sweep(material: str, model: str, frozen_dir: Path | None = None) -> dict[str, Any]:
    """Re-run the stored sweep of a shipped checkpoint on today's code and metric definition
    and store it in place (the weights, Table I and provenance stay as they are; the content
    hash changes with the metadata). Used when the metric definition changes."""
    from estimators.estimator import FROZEN_DIR, FrozenEstimator

    path = (frozen_dir or FROZEN_DIR) / f"{material}-{model}.safetensors"
    est = FrozenEstimator.load(path)
    sweep = sweep_check(est, material)
    est.with_training_info({"sweep_check": sweep}).save(path)
    return {k: v for k, v in sweep.items() if k != "rows"}


def report_markdown(frozen_dir: Path | None = None) -> str:
    """Table I and the sweep check of the shipped checkpoints, as markdown for docs/."""
    from estimators.estimator import FROZEN_DIR, FrozenEstimator

    folder = frozen_dir or FROZEN_DIR
    lines: list[str] = []
    for material in MATERIAL_NAMES:
        cols = []
        for model in ("affine", "polynomial"):
            path = folder / f"{material}-{model}.safetensors"
            if path.is_file():
                cols.append((model, FrozenEstimator.load(path)))
        if not cols:
            continue
        lines += [
            f"**{material}** (twin commit "
            f"`{cols[0][1].metadata['training']['provenance']['twin_commit'][:10]}`)",
            "",
            "| | " + " | ".join(m for m, _ in cols) + " |",
            "|---|" + "---|" * len(cols),
        ]
        tables = [e.metadata["training"]["test_table"] for _, e in cols]
        seg = {"affine": ("q1", "q2"), "polynomial": ("c2", "c3")}
        lines.append(
            "| NRMSE seg. 1 | "
            + " | ".join(
                f"{100 * t['nrmse_seg1']:.1f}% ({seg[m][0]})"
                for (m, _), t in zip(cols, tables, strict=True)
            )
            + " |"
        )
        lines.append(
            "| NRMSE seg. 2 | "
            + " | ".join(
                f"{100 * t['nrmse_seg2']:.1f}% ({seg[m][1]})"
                for (m, _), t in zip(cols, tables, strict=True)
            )
            + " |"
        )
        lines.append(
            "| Abs. tip err. [mm] | "
            + " | ".join(
                f"{t['abs_tip_error_mean_mm']:.1f} ± {t['abs_tip_error_std_mm']:.1f}"
                for t in tables
            )
            + " |"
        )
        lines.append(
            "| Rel. tip err. | "
            + " | ".join(f"{100 * t['rel_tip_error']:.1f}%" for t in tables)
            + " |"
        )
        lines.append(
            "| true tip range [mm] | "
            + " | ".join(f"{t['tip_range_mm']:.0f}" for t in tables)
            + " |"
        )
        lines.append(
            "| final training loss | "
            + " | ".join(f"{e.metadata['training']['final_loss']:.4f}" for _, e in cols)
            + " |"
        )
        lines.append(
            "| content hash | " + " | ".join(f"`{e.content_hash[:12]}`" for _, e in cols) + " |"
        )
        lines.append("")
    for material in MATERIAL_NAMES:
        for model in ("affine", "polynomial"):
            path = folder / f"{material}-{model}.safetensors"
            if not path.is_file():
                continue
            sweep = FrozenEstimator.load(path).metadata["training"].get("sweep_check")
            if not sweep:
                continue
            # Sweeps stored before the TWI's field was recorded are of the lab displacement.
            field = sweep.get("twi_field", "displacement")
            frame = sweep.get("twi_frame", "lab")
            lines += [
                f"**{material}-{model}** (TWI of the {frame}-frame {field}): "
                f"{sweep['within_tolerance']} of "
                f"{sweep['n_settings']} settings within both tolerances; TWI error mean "
                f"{sweep['twi_error_mean']:.3f}, max {sweep['twi_error_max']:.3f}; tip "
                f"deflection relative error mean "
                f"{100 * sweep['tip_deflection_rel_error_mean']:.1f}%, max "
                f"{100 * sweep['tip_deflection_rel_error_max']:.1f}%",
                "",
                "| f/f0 | A [deg] | TWI est | TWI true | |err| | tip defl. est [deg] "
                "| true [deg] | rel. err | OOD |",
                "|---|---|---|---|---|---|---|---|---|",
            ]
            for r in sweep["rows"]:
                lines.append(
                    f"| {r['ratio']:.2f} | {r['amplitude_deg']:.0f} | {r['twi_est']:.3f} | "
                    f"{r['twi_true']:.3f} | {r['twi_error']:.3f} | "
                    f"{math.degrees(r['tip_deflection_est_rad']):.1f} | "
                    f"{math.degrees(r['tip_deflection_true_rad']):.1f} | "
                    f"{100 * r['tip_deflection_rel_error']:.1f}% | "
                    f"{'yes' if r['out_of_distribution'] else 'no'} |"
                )
            lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    import sys

    # python -m orchestrator.estimator_reproduce [--noise-floor MATERIAL]
    #                                            [--refresh-sweep MATERIAL MODEL]
    if sys.argv[1:2] == ["--noise-floor"] and len(sys.argv) == 3:
        print(noise_floor_markdown(sys.argv[2]))
    elif sys.argv[1:2] == ["--refresh-sweep"] and len(sys.argv) == 4:
        print(refresh_sweep(sys.argv[2], sys.argv[3]))
    elif len(sys.argv) == 1:
        print(report_markdown())
    else:
        sys.exit(
            "usage: python -m orchestrator.estimator_reproduce "
            "[--noise-floor MATERIAL | --refresh-sweep MATERIAL MODEL]"
        )
