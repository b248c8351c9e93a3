"""Training a shape estimator with the paper's recipe, seeded and reproducible on CPU.

The paper: SGD with momentum 0.8, learning rate 0.01 decayed by 0.85 every epoch, 35 epochs
for Dragon Skin and 20 for Ecoflex, a bidirectional LSTM then two fully connected layers.
It leaves open the batch size, window length and hidden size: those are ours (see
docs/estimator.md for why each value). Long recordings are cut into overlapping windows;
pressures and labels are both normalised with statistics of the training data, which the
checkpoint stores.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from importlib import metadata as importlib_metadata
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from estimators.checkpoint import Checkpoint, content_hash
from estimators.dataset import ShapeDataset
from estimators.estimator import OUTPUT_MODELS, FrozenEstimator
from estimators.lstm import Architecture, ShapeLSTM, state_to_numpy
from estimators.resampling import interpolate_labels, resample_to_rate

PAPER_EPOCHS = {"dragonskin": 35, "ecoflex": 20}


@dataclass(frozen=True)
class TrainingConfig:
    """The recipe. Defaults are the paper's where it says, ours where it is silent."""

    model: str = "affine"  # "affine" (q1, q2) or "polynomial" (c1, c2, c3)
    epochs: int | None = None  # None: the paper's 35 (Dragon Skin) or 20 (Ecoflex)
    learning_rate: float = 0.01
    momentum: float = 0.8
    lr_decay: float = 0.85  # multiplied into the learning rate after every epoch
    # "sgd" (the paper's, with momentum and lr_decay) or "adam" (Adam with a cosine decay of
    # the learning rate to zero over the epochs; momentum and lr_decay unused): see
    # docs/estimator.md for why the shipped checkpoints use the latter.
    optimizer: str = "sgd"
    grad_clip: float | None = None  # clip the gradient's global norm (None: no clipping)
    batch_size: int = 4
    window_steps: int = 200  # 2 s at 100 Hz: several cycles of the slowest wave
    train_hop_steps: int = 10  # stride between training windows (overlap gives many windows)
    inference_hop_steps: int = 100
    min_steps: int = 100  # shortest recording the estimator accepts (1 s at 100 Hz)
    hidden_size: int = 32
    fc_size: int = 32
    estimator_rate_hz: float = 100.0
    input_centering: str = "median"  # subtract each recording's median ("none": absolute)
    ood_margin: float = 0.5  # flag inputs beyond the training range +- margin * its span
    ood_offset_kpa: float = 10.0  # flag a recording whose median sits this far from training's
    seed: int = 0

    def __post_init__(self) -> None:
        if self.model not in OUTPUT_MODELS:
            raise ValueError(f"model must be one of {sorted(OUTPUT_MODELS)}, got {self.model!r}")
        if self.epochs is not None and self.epochs < 1:
            raise ValueError(f"epochs must be >= 1, got {self.epochs}")
        for name in (
            "batch_size",
            "window_steps",
            "train_hop_steps",
            "inference_hop_steps",
            "min_steps",
            "hidden_size",
            "fc_size",
        ):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.inference_hop_steps > self.window_steps:
            raise ValueError("inference_hop_steps must not exceed window_steps")
        if self.min_steps > self.window_steps:
            raise ValueError("min_steps must not exceed window_steps")
        for name in ("learning_rate", "estimator_rate_hz"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not 0 <= self.momentum < 1 or not 0 < self.lr_decay <= 1:
            raise ValueError("momentum must be in [0, 1) and lr_decay in (0, 1]")
        if self.optimizer not in ("sgd", "adam"):
            raise ValueError(f"optimizer must be 'sgd' or 'adam', got {self.optimizer!r}")
        if self.grad_clip is not None and not self.grad_clip > 0:
            raise ValueError(f"grad_clip must be > 0 or None, got {self.grad_clip}")
        if self.input_centering not in ("none", "median"):
            raise ValueError(
                f"input_centering must be 'none' or 'median', got {self.input_centering!r}"
            )
        if not self.ood_margin >= 0:
            raise ValueError(f"ood_margin must be >= 0, got {self.ood_margin}")
        if not self.ood_offset_kpa > 0:
            raise ValueError(f"ood_offset_kpa must be > 0, got {self.ood_offset_kpa}")

    def epochs_for(self, material: str) -> int:
        return self.epochs if self.epochs is not None else PAPER_EPOCHS.get(material, 35)


@dataclass
class PreparedSequence:
    """One recording on the estimator clock: centred pressures, targets, usable mask."""

    t_s: NDArray[np.float64]
    pressure_kpa: NDArray[np.float64]
    target: NDArray[np.float64]
    usable: NDArray[np.bool_]
    median_kpa: NDArray[np.float64]  # per channel, before centring


@dataclass
class TrainingResult:
    estimator: FrozenEstimator
    epoch_losses: list[float] = field(default_factory=list)


def labels_for(dataset: ShapeDataset, model: str) -> NDArray[np.float64]:
    return dataset.label_q if model == "affine" else dataset.label_poly_c


def prepare(dataset: ShapeDataset, config: TrainingConfig) -> PreparedSequence:
    """Resample one dataset's pressures to the estimator clock and its labels onto it."""
    t_e, p_e = resample_to_rate(
        dataset.sensor_t_s,
        dataset.pressure_kpa,
        dataset.sample_rate_hz,
        config.estimator_rate_hz,
    )
    median = np.median(p_e, axis=0)
    if config.input_centering == "median":
        p_e = p_e - median
    target, usable = interpolate_labels(
        dataset.label_t_s, labels_for(dataset, config.model), dataset.label_valid, t_e
    )
    return PreparedSequence(t_e, p_e, target, usable, median)


def _windows(seqs: Sequence[PreparedSequence], window: int, hop: int) -> list[tuple[int, int]]:
    """(sequence index, start) of training windows that are at least half usable."""
    out: list[tuple[int, int]] = []
    for i, s in enumerate(seqs):
        n = s.t_s.shape[0]
        if n < window:
            raise ValueError(
                f"training recording {i} has {n} steps, fewer than the window ({window})"
            )
        for start in range(0, n - window + 1, hop):
            if s.usable[start : start + window].mean() >= 0.5:
                out.append((i, start))
    if not out:
        raise ValueError("no training window has enough valid labels")
    return out


def _software_version() -> str:
    try:
        return importlib_metadata.version("tentacle")
    except importlib_metadata.PackageNotFoundError:
        return "unknown"


def train_estimator(
    datasets: Sequence[ShapeDataset],
    config: TrainingConfig = TrainingConfig(),
    *,
    progress: bool = True,
    provenance: dict[str, Any] | None = None,
) -> TrainingResult:
    """Train one estimator on the datasets (all of one tentacle); returns it frozen."""
    channels, material = _check_datasets(datasets)
    epochs = config.epochs_for(material)

    seqs = [prepare(d, config) for d in datasets]
    all_p = np.concatenate([s.pressure_kpa for s in seqs])
    all_y = np.concatenate([s.target[s.usable] for s in seqs])
    in_mean, in_std = all_p.mean(axis=0), all_p.std(axis=0)
    out_mean, out_std = all_y.mean(axis=0), all_y.std(axis=0)
    if np.any(in_std <= 0) or np.any(out_std <= 0):
        raise ValueError(
            "training data has a constant pressure channel or label: cannot normalise it"
        )
    x_all = [((s.pressure_kpa - in_mean) / in_std).astype(np.float32) for s in seqs]
    y_all = [
        ((np.where(s.usable[:, None], s.target, 0.0) - out_mean) / out_std).astype(np.float32)
        for s in seqs
    ]
    m_all = [s.usable.astype(np.float32) for s in seqs]
    windows = _windows(seqs, config.window_steps, config.train_hop_steps)

    arch = Architecture(
        len(channels), config.hidden_size, config.fc_size, len(OUTPUT_MODELS[config.model])
    )
    threads = torch.get_num_threads()
    deterministic = torch.are_deterministic_algorithms_enabled()
    torch.set_num_threads(1)  # one thread: the same numbers on any machine's CPU
    torch.use_deterministic_algorithms(True)
    try:
        model, losses = _fit(arch, x_all, y_all, m_all, windows, config, epochs, progress)
    finally:
        torch.set_num_threads(threads)
        torch.use_deterministic_algorithms(deterministic)

    tensors = state_to_numpy(model)
    meta = _metadata(
        config,
        datasets,
        channels,
        material,
        arch,
        (in_mean, in_std, out_mean, out_std),
        all_p,
        seqs,
        n_windows=len(windows),
        losses=losses,
        epochs=epochs,
        provenance=provenance,
    )
    from estimators.checkpoint import FORMAT_NAME, FORMAT_VERSION

    meta = {**meta, "format": FORMAT_NAME, "version": FORMAT_VERSION}
    ckpt = Checkpoint(tensors=tensors, metadata=meta, content_hash=content_hash(tensors, meta))
    return TrainingResult(FrozenEstimator(ckpt), losses)


def _check_datasets(datasets: Sequence[ShapeDataset]) -> tuple[tuple[str, ...], str]:
    """The datasets' common channels and material ("other" for a mix); one tentacle only."""
    if not datasets:
        raise ValueError("datasets: need at least one training dataset")
    channels = tuple(datasets[0].channels)
    materials = {d.material for d in datasets}
    lengths = {round(d.length_m, 6) for d in datasets}
    for i, d in enumerate(datasets):
        if tuple(d.channels) != channels:
            raise ValueError(f"dataset {i} has channels {d.channels}, dataset 0 has {channels}")
    if len(lengths) != 1:
        raise ValueError(f"datasets describe tentacles of different lengths {sorted(lengths)}")
    return channels, materials.pop() if len(materials) == 1 else "other"


def _metadata(
    config: TrainingConfig,
    datasets: Sequence[ShapeDataset],
    channels: tuple[str, ...],
    material: str,
    arch: Architecture,
    norm: tuple[NDArray[np.float64], ...],
    all_p: NDArray[np.float64],
    seqs: Sequence[PreparedSequence],
    *,
    n_windows: int,
    losses: list[float],
    epochs: int,
    provenance: dict[str, Any] | None,
) -> dict[str, Any]:
    """The checkpoint's metadata: all the estimator needs to run, and how it was trained.

    ``norm`` is (input mean, input std, output mean, output std).
    """
    in_mean, in_std, out_mean, out_std = norm
    return {
        "output_model": config.model,
        "outputs": list(OUTPUT_MODELS[config.model]),
        "channels": list(channels),
        "material": material,
        "length_m": float(datasets[0].length_m),
        "architecture": arch.to_dict(),
        "estimator_rate_hz": float(config.estimator_rate_hz),
        "window_steps": config.window_steps,
        "inference_hop_steps": config.inference_hop_steps,
        "min_steps": config.min_steps,
        "input_centering": config.input_centering,
        "normalisation": {
            "input_mean": in_mean.tolist(),
            "input_std": in_std.tolist(),
            "output_mean": out_mean.tolist(),
            "output_std": out_std.tolist(),
        },
        "training_range_kpa": {
            "min": all_p.min(axis=0).tolist(),
            "max": all_p.max(axis=0).tolist(),
        },
        "ood_margin": float(config.ood_margin),
        "median_range_kpa": {
            "min": np.min([s.median_kpa for s in seqs], axis=0).tolist(),
            "max": np.max([s.median_kpa for s in seqs], axis=0).tolist(),
        },
        "ood_offset_kpa": float(config.ood_offset_kpa),
        "training": {
            "recipe": {**asdict(config), "epochs": epochs},
            "datasets": [
                {
                    "content_hash": d.content_hash(),
                    "material": d.material,
                    "duration_s": d.duration_s,
                    "provenance": d.provenance,
                }
                for d in datasets
            ],
            "n_windows": n_windows,
            "epoch_losses": [round(v, 8) for v in losses],
            "final_loss": round(losses[-1], 8),
            "torch_version": torch.__version__,
            **({"provenance": provenance} if provenance else {}),
        },
        "software_version": _software_version(),
    }


def _optimizer(
    model: ShapeLSTM, config: TrainingConfig, epochs: int
) -> tuple[torch.optim.Optimizer, torch.optim.lr_scheduler.LRScheduler]:
    """The optimiser and its per-epoch learning-rate schedule."""
    if config.optimizer == "sgd":  # the paper's
        opt: torch.optim.Optimizer = torch.optim.SGD(
            model.parameters(), lr=config.learning_rate, momentum=config.momentum
        )
        return opt, torch.optim.lr_scheduler.ExponentialLR(opt, gamma=config.lr_decay)
    opt = torch.optim.Adam(model.parameters(), lr=config.learning_rate)
    return opt, torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=epochs)


def _fit(
    arch: Architecture,
    x_all: list[NDArray[np.float32]],
    y_all: list[NDArray[np.float32]],
    m_all: list[NDArray[np.float32]],
    windows: list[tuple[int, int]],
    config: TrainingConfig,
    epochs: int,
    progress: bool,
) -> tuple[ShapeLSTM, list[float]]:
    torch.manual_seed(config.seed)
    gen = torch.Generator().manual_seed(config.seed)
    model = ShapeLSTM(arch)
    opt, sched = _optimizer(model, config, epochs)
    w = config.window_steps
    xs = [torch.from_numpy(a) for a in x_all]
    ys = [torch.from_numpy(a) for a in y_all]
    ms = [torch.from_numpy(a) for a in m_all]
    n_batches = math.ceil(len(windows) / config.batch_size)
    losses: list[float] = []

    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    bar = Progress(
        TextColumn("[bold]training[/] epoch {task.fields[epoch]}/{task.fields[epochs]}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("loss {task.fields[loss]}"),
        console=Console(stderr=True),
        disable=not progress,
        transient=False,
    )
    with bar:
        task = bar.add_task("train", total=epochs * n_batches, epoch=0, epochs=epochs, loss="-")
        for epoch in range(epochs):
            model.train()
            order = torch.randperm(len(windows), generator=gen).tolist()
            total, count = 0.0, 0.0
            for b in range(n_batches):
                chosen = [
                    windows[j] for j in order[b * config.batch_size : (b + 1) * config.batch_size]
                ]
                xb = torch.stack([xs[i][s : s + w] for i, s in chosen])
                yb = torch.stack([ys[i][s : s + w] for i, s in chosen])
                mb = torch.stack([ms[i][s : s + w] for i, s in chosen]).unsqueeze(-1)
                err = (model(xb) - yb) ** 2 * mb
                loss = err.sum() / (mb.sum() * yb.shape[-1])
                opt.zero_grad()
                loss.backward()
                if config.grad_clip is not None:
                    torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
                opt.step()
                total += float(loss.detach()) * len(chosen)
                count += len(chosen)
                bar.update(task, advance=1, epoch=epoch + 1, loss=f"{total / count:.4f}")
            losses.append(total / count)
            sched.step()
    model.eval()
    return model, losses
