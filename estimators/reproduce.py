"""Train, score and freeze a shipped estimator; the shipped checkpoints' tables for docs/.

``train_and_freeze`` is the estimator's half of ``tentacle estimator reproduce``: train on
the given recordings with the shipped recipe (``estimators.recipes``), score Table I on the
held-out ones, store the twin's sweep check, freeze. The recordings and the sweep come from
the twin (``drivers.sim.estimator_data``, ``drivers.sim.estimator_sweep``); the command
joins the two, since estimators never import drivers. ``python -m estimators.reproduce``
prints the shipped checkpoints' Table I and sweeps as markdown for docs/estimator.md.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from estimators.dataset import ShapeDataset
from estimators.estimator import FROZEN_DIR, FrozenEstimator
from estimators.recipes import (
    ESTIMATOR_DATA_TWIN,
    MATERIAL_NAMES,
    STEADY_RECIPES,
    TEST_SEEDS,
    TRAIN_SEEDS,
)

MODELS = ("affine", "polynomial")
# Table I's two segments are reported on these outputs of each model.
_SEGMENT_OUTPUTS = {"affine": ("q1", "q2"), "polynomial": ("c2", "c3")}


def reproduce_provenance(material: str, model: str, twin: dict[str, Any]) -> dict[str, Any]:
    """What a rebuilt checkpoint records about its data (``twin``: the twin's git commit)."""
    return {
        **twin,
        "train_seeds": list(TRAIN_SEEDS),
        "steady_seeds": {r.name: list(r.seeds) for r in STEADY_RECIPES},
        "test_seeds": list(TEST_SEEDS),
        "data_twin_overrides": dict(ESTIMATOR_DATA_TWIN),
        "command": f"tentacle estimator reproduce --material {material} --model {model}",
    }


def train_and_freeze(
    material: str,
    model: str,
    train: Sequence[ShapeDataset],
    test: Sequence[ShapeDataset],
    out_dir: Path,
    *,
    recipe: dict[str, Any],
    provenance: dict[str, Any],
    sweep: Callable[[FrozenEstimator], dict[str, Any]] | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Training, Table I, the sweep check, the checkpoint. Returns a summary (also stored).

    Args:
        train, test: the training and held-out recordings.
        recipe: TrainingConfig fields (the shipped recipe, sized to the material).
        sweep: the twin's sweep check of a trained estimator; ``None`` skips it.
    """
    from estimators.evaluation import table_one
    from estimators.training import TrainingConfig, train_estimator

    config = TrainingConfig(model=model, **recipe)
    result = train_estimator(list(train), config, progress=progress, provenance=provenance)
    row = table_one(result.estimator, list(test)).to_dict()
    checked = sweep(result.estimator) if sweep is not None else None
    est = result.estimator.with_training_info(
        {
            "test_table": row,
            "test_datasets": [d.content_hash() for d in test],
            **({"sweep_check": checked} if checked is not None else {}),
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
        **({"sweep": {k: v for k, v in checked.items() if k != "rows"}} if checked else {}),
        **provenance,
    }


def store_sweep(path: Path, sweep: dict[str, Any]) -> None:
    """Replace the stored sweep check of the checkpoint at ``path`` (weights unchanged)."""
    FrozenEstimator.load(path).with_training_info({"sweep_check": sweep}).save(path)


# ---------------------------------------------------------------------------- docs tables


def report_markdown(frozen_dir: Path | None = None) -> str:
    """Table I and the sweep check of the shipped checkpoints, as markdown for docs/."""
    folder = frozen_dir or FROZEN_DIR
    lines: list[str] = []
    for material in MATERIAL_NAMES:
        cols = [
            (model, FrozenEstimator.load(path))
            for model in MODELS
            if (path := folder / f"{material}-{model}.safetensors").is_file()
        ]
        if cols:
            lines += _table_one_lines(material, cols)
    for material in MATERIAL_NAMES:
        for model in MODELS:
            path = folder / f"{material}-{model}.safetensors"
            if not path.is_file():
                continue
            sweep = FrozenEstimator.load(path).metadata["training"].get("sweep_check")
            if sweep:
                lines += _sweep_lines(f"{material}-{model}", sweep)
    return "\n".join(lines)


def _row(label: str, cells: Sequence[str]) -> str:
    return f"| {label} | " + " | ".join(cells) + " |"


def _table_one_lines(material: str, cols: list[tuple[str, FrozenEstimator]]) -> list[str]:
    """One material's Table I: a column per model."""
    commit = cols[0][1].metadata["training"]["provenance"]["twin_commit"][:10]
    tables = [e.metadata["training"]["test_table"] for _, e in cols]
    models = [m for m, _ in cols]
    seg = [_SEGMENT_OUTPUTS[m] for m in models]
    return [
        f"**{material}** (twin commit `{commit}`)",
        "",
        "| | " + " | ".join(models) + " |",
        "|---|" + "---|" * len(cols),
        _row(
            "NRMSE seg. 1",
            [f"{100 * t['nrmse_seg1']:.1f}% ({s[0]})" for s, t in zip(seg, tables, strict=True)],
        ),
        _row(
            "NRMSE seg. 2",
            [f"{100 * t['nrmse_seg2']:.1f}% ({s[1]})" for s, t in zip(seg, tables, strict=True)],
        ),
        _row(
            "Abs. tip err. [mm]",
            [f"{t['abs_tip_error_mean_mm']:.1f} ± {t['abs_tip_error_std_mm']:.1f}" for t in tables],
        ),
        _row("Rel. tip err.", [f"{100 * t['rel_tip_error']:.1f}%" for t in tables]),
        _row("true tip range [mm]", [f"{t['tip_range_mm']:.0f}" for t in tables]),
        _row(
            "final training loss",
            [f"{e.metadata['training']['final_loss']:.4f}" for _, e in cols],
        ),
        _row("content hash", [f"`{e.content_hash[:12]}`" for _, e in cols]),
        "",
    ]


def _sweep_lines(name: str, sweep: dict[str, Any]) -> list[str]:
    """One checkpoint's stored sweep check: the summary sentence and a row per setting."""
    # Sweeps stored before the TWI's field was recorded are of the lab displacement.
    field = sweep.get("twi_field", "displacement")
    frame = sweep.get("twi_frame", "lab")
    lines = [
        f"**{name}** (TWI of the {frame}-frame {field}): "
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
    return lines


if __name__ == "__main__":
    print(report_markdown())
