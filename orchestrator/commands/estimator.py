"""``tentacle estimator train | evaluate | info | reproduce``: the frozen shape estimator.

Torch is imported inside the commands only, so ``tentacle --help`` stays fast.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from orchestrator.console.terminal import stderr_console, table_console
from orchestrator.errors import UserInputError

app = typer.Typer(
    help="Train, evaluate and inspect frozen LSTM shape estimators.", no_args_is_help=True
)
_err = stderr_console()

MATERIAL_PRESETS = ("dragonskin", "ecoflex")


def _load_datasets(paths: list[Path]) -> list[Any]:
    from estimators.dataset import load_dataset

    out = []
    for p in paths:
        try:
            out.append(load_dataset(p))
        except ValueError as exc:
            raise UserInputError(f"DATASET {exc}") from exc
    return out


def _load_estimator(file: str, what: str = "FILE") -> Any:
    from estimators.estimator import FrozenEstimator

    try:
        return FrozenEstimator.load(file)
    except ValueError as exc:
        raise UserInputError(f"{what} {exc}") from exc


@app.command()
def train(
    datasets: Annotated[list[Path], typer.Argument(help="training dataset files (.npz)")],
    out: Annotated[Path, typer.Option("--out", help="checkpoint to write (.safetensors)")],
    model: Annotated[str, typer.Option(help="affine (q1, q2) or polynomial (c1..c3)")] = "affine",
    epochs: Annotated[
        int | None, typer.Option(help="default: the paper's 35 (Dragon Skin) / 20 (Ecoflex)")
    ] = None,
    seed: Annotated[int, typer.Option(help="seed of initialisation and window order")] = 0,
    batch_size: Annotated[int | None, typer.Option(help="windows per optimiser step")] = None,
    recipe: Annotated[
        str,
        typer.Option(
            help="paper (SGD, momentum 0.8, lr 0.01 x 0.85 per epoch) or shipped (Adam, "
            "cosine decay, 60 epochs: how the shipped checkpoints were trained)"
        ),
    ] = "paper",
    json_out: Annotated[bool, typer.Option("--json", help="print the summary as JSON")] = False,
) -> None:
    """Train an estimator on DATASET... (the paper's recipe by default) and freeze it to --out."""
    from estimators.recipes import SHIPPED_RECIPE
    from estimators.training import TrainingConfig, train_estimator

    if model not in ("affine", "polynomial"):
        raise UserInputError(f"--model must be 'affine' or 'polynomial', got {model!r}")
    if recipe not in ("paper", "shipped"):
        raise UserInputError(f"--recipe must be 'paper' or 'shipped', got {recipe!r}")
    if out.suffix != ".safetensors":
        out = out.with_suffix(".safetensors")
    if not out.parent.is_dir():
        raise UserInputError(f"--out {out}: folder {out.parent} does not exist")
    loaded = _load_datasets(datasets)
    kwargs: dict[str, Any] = dict(SHIPPED_RECIPE) if recipe == "shipped" else {}
    kwargs.update(model=model, seed=seed)
    if epochs is not None or recipe == "paper":
        kwargs["epochs"] = epochs
    if batch_size is not None:
        kwargs["batch_size"] = batch_size
    try:
        config = TrainingConfig(**kwargs)
        result = train_estimator(loaded, config, progress=not json_out)
    except ValueError as exc:
        raise UserInputError(str(exc)) from exc
    digest = result.estimator.save(out)
    summary = {
        "out": str(out),
        "content_hash": digest,
        "final_loss": result.epoch_losses[-1],
        "epochs": len(result.epoch_losses),
    }
    if json_out:
        print(json.dumps(summary))
    else:
        _err.print(f"wrote {out} ({digest[:12]}), final loss {summary['final_loss']:.4g}")


def _table_rows(results: list[tuple[str, dict[str, Any]]]) -> Table:
    table = Table(title="Table I: reconstruction error on the test recordings")
    table.add_column("")
    for name, _ in results:
        table.add_column(name)
    rows = [
        ("NRMSE seg. 1", lambda r: f"{100 * r['nrmse_seg1']:.1f}%"),
        ("NRMSE seg. 2", lambda r: f"{100 * r['nrmse_seg2']:.1f}%"),
        (
            "Abs. tip err. [mm]",
            lambda r: f"{r['abs_tip_error_mean_mm']:.1f} ± {r['abs_tip_error_std_mm']:.1f}",
        ),
        ("Rel. tip err.", lambda r: f"{100 * r['rel_tip_error']:.1f}%"),
        ("tip range [mm]", lambda r: f"{r['tip_range_mm']:.0f}"),
        ("frames", lambda r: str(r["n_frames"])),
        ("out of distribution", lambda r: "yes" if r["out_of_distribution"] else "no"),
    ]
    for label, fmt in rows:
        table.add_row(label, *(fmt(r) for _, r in results))
    return table


@app.command()
def evaluate(
    file: Annotated[str, typer.Argument(help="checkpoint file or shipped estimator name")],
    datasets: Annotated[list[Path], typer.Argument(help="held-out test dataset files")],
    compare: Annotated[
        str | None, typer.Option(help="a second estimator, shown side by side")
    ] = None,
    json_out: Annotated[bool, typer.Option("--json", help="print one JSON document")] = False,
) -> None:
    """The paper's Table I (NRMSE per segment, tip errors) for FILE on DATASET..."""
    from estimators.evaluation import table_one

    estimators = [(file, _load_estimator(file))]
    if compare is not None:
        estimators.append((compare, _load_estimator(compare, "--compare")))
    loaded = _load_datasets(datasets)
    results = []
    for name, est in estimators:
        try:
            row = table_one(est, loaded).to_dict()
        except ValueError as exc:
            raise UserInputError(f"{name}: {exc}") from exc
        row["content_hash"] = est.content_hash
        results.append((name, row))
    if json_out:
        print(
            json.dumps(
                {
                    "datasets": [str(p) for p in datasets],
                    "estimators": {name: row for name, row in results},
                }
            )
        )
    else:
        table_console().print(_table_rows([(f"{n} ({r['model']})", r) for n, r in results]))


def _table_line(row: dict[str, Any] | None) -> str:
    if not row:
        return "-"
    return (
        f"NRMSE {100 * row['nrmse_seg1']:.1f}% / {100 * row['nrmse_seg2']:.1f}%, tip "
        f"{row['abs_tip_error_mean_mm']:.1f} ± {row['abs_tip_error_std_mm']:.1f} mm "
        f"({100 * row['rel_tip_error']:.1f}%)"
    )


@app.command()
def info(
    file: Annotated[str, typer.Argument(help="checkpoint file or shipped estimator name")],
    json_out: Annotated[bool, typer.Option("--json", help="print one JSON document")] = False,
) -> None:
    """What a checkpoint is: model, clock, architecture, training data and metrics."""
    from estimators.checkpoint import load_checkpoint
    from estimators.shipped import find_checkpoint

    try:
        ckpt = load_checkpoint(find_checkpoint(file))
    except ValueError as exc:
        raise UserInputError(f"FILE {exc}") from exc
    meta = ckpt.metadata
    n_params = int(sum(t.size for t in ckpt.tensors.values()))
    doc = {"content_hash": ckpt.content_hash, "parameters": n_params, **meta}
    if json_out:
        print(json.dumps(doc))
        return
    table = Table(title=f"estimator {file}", show_header=False)
    training = meta.get("training", {})
    for key, value in (
        ("content hash", ckpt.content_hash),
        ("output model", f"{meta['output_model']} ({', '.join(meta['outputs'])})"),
        ("material / length", f"{meta.get('material')} / {meta.get('length_m')} m"),
        ("channels", ", ".join(meta["channels"])),
        (
            "estimator clock",
            f"{meta['estimator_rate_hz']:g} Hz, window {meta['window_steps']} steps",
        ),
        ("architecture", json.dumps(meta["architecture"])),
        ("parameters", str(n_params)),
        (
            "epochs / final loss",
            f"{len(training.get('epoch_losses', []))} / {training.get('final_loss')}",
        ),
        ("training data", ", ".join(d["content_hash"][:12] for d in training.get("datasets", []))),
        ("software", str(meta.get("software_version"))),
        ("twin commit", str(training.get("provenance", {}).get("twin_commit", "-"))),
        ("test Table I", _table_line(training.get("test_table"))),
    ):
        table.add_row(key, value)
    table_console().print(table)


@app.command()
def reproduce(
    material: Annotated[str, typer.Option(help="dragonskin or ecoflex")],
    model: Annotated[str, typer.Option(help="affine or polynomial")] = "affine",
    out_dir: Annotated[
        Path | None, typer.Option(help="where the checkpoint goes (default: the shipped folder)")
    ] = None,
    data_dir: Annotated[Path, typer.Option(help="where the twin's datasets go")] = Path(
        "build/estimator-data"
    ),
    json_out: Annotated[bool, typer.Option("--json", help="print one JSON document")] = False,
) -> None:
    """Rebuild a shipped estimator from seeded twin data (datasets, training, Table I)."""
    if material not in MATERIAL_PRESETS:
        raise UserInputError(f"--material must be one of {MATERIAL_PRESETS}, got {material!r}")
    if model not in ("affine", "polynomial"):
        raise UserInputError(f"--model must be 'affine' or 'polynomial', got {model!r}")
    # The twin makes the data and checks the result; estimators train and freeze: the
    # command joins them (estimators never import drivers).
    from drivers.sim.estimator_data import make_datasets, shipped_recipe, twin_commit
    from drivers.sim.estimator_sweep import sweep_check
    from estimators.estimator import FROZEN_DIR
    from estimators.reproduce import reproduce_provenance, train_and_freeze

    train, test = make_datasets(material, data_dir)
    doc = train_and_freeze(
        material,
        model,
        train,
        test,
        out_dir or FROZEN_DIR,
        recipe=shipped_recipe(material),
        provenance=reproduce_provenance(material, model, twin_commit()),
        sweep=lambda estimator: sweep_check(estimator, material),
        progress=not json_out,
    )
    if json_out:
        print(json.dumps(doc))
    else:
        _err.print(json.dumps(doc, indent=2))
