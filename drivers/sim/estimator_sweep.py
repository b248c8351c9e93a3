"""The shipped estimators against the twin's truth: the TWI/tip-deflection sweep, the noise floor.

``sweep_check(estimator, material)`` scores the example campaigns' settings on the
campaigns' twin (stored in each shipped checkpoint); ``noise_floor_study`` repeats the
slowest settings over many trials. ``python -m drivers.sim.estimator_sweep --noise-floor
MATERIAL`` prints the study as markdown for docs/estimator.md; ``--refresh-sweep MATERIAL
MODEL`` re-runs a shipped checkpoint's stored sweep on today's code.
"""

from __future__ import annotations

import math
import statistics
import sys
from pathlib import Path
from typing import Any

from drivers.sim.twin import Twin
from drivers.waveform import Waveform
from estimators.estimator import FROZEN_DIR, FrozenEstimator
from estimators.metrics import DEFAULT_FIELD, DEFAULT_FRAME, score_trial
from estimators.recipes import ESTIMATOR_DATA_TWIN
from estimators.reproduce import store_sweep

SWEEP_SEED = 1  # the twin the example campaigns run on (sim://<material>?seed=1)
# f/f0 across the campaigns' search space (0.1-1.5) at their amplitudes, and the static
# sweep's 20 deg up to its 7 Hz.
SWEEP_RATIOS = (0.1, 0.15, 0.25, 0.4, 0.6, 0.8, 1.0, 1.15, 1.3, 1.5)
SWEEP_AMPLITUDES_DEG = (10.0, 20.0, 30.0)
SWEEP_FAST = ((1.75, 20.0), (2.0, 20.0), (2.2, 20.0))
TWI_TOLERANCE = 0.05
TIP_DEFLECTION_TOLERANCE = 0.05  # relative


def score_setting(
    estimator: FrozenEstimator,
    twin: Twin,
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
    estimator: FrozenEstimator,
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
    estimator: FrozenEstimator,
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
    shipped: dict[str, float] = {}
    cases = [("twin as shipped", shipped, s) for s in settings]
    cases += [(name, overrides, variant_setting) for name, overrides in variants.items()]
    rows: list[dict[str, Any]] = []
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


def refresh_sweep(material: str, model: str, frozen_dir: Path | None = None) -> dict[str, Any]:
    """Re-run the stored sweep of a shipped checkpoint on today's code and metric definition
    and store it in place (the weights, Table I and provenance stay as they are; the content
    hash changes with the metadata). Used when the metric definition changes."""
    path = (frozen_dir or FROZEN_DIR) / f"{material}-{model}.safetensors"
    sweep = sweep_check(FrozenEstimator.load(path), material)
    store_sweep(path, sweep)
    return {k: v for k, v in sweep.items() if k != "rows"}


def main(argv: list[str]) -> None:
    """``--noise-floor MATERIAL`` or ``--refresh-sweep MATERIAL MODEL``."""
    if argv[:1] == ["--noise-floor"] and len(argv) == 2:
        print(noise_floor_markdown(argv[1]))
    elif argv[:1] == ["--refresh-sweep"] and len(argv) == 3:
        print(refresh_sweep(argv[1], argv[2]))
    else:
        sys.exit(
            "usage: python -m drivers.sim.estimator_sweep "
            "--noise-floor MATERIAL | --refresh-sweep MATERIAL MODEL"
        )


if __name__ == "__main__":
    main(sys.argv[1:])
