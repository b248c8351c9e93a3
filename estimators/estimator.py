"""FrozenEstimator: a loaded checkpoint that turns a recording's pressures into shape.

``FrozenEstimator.load(path_or_shipped_name).estimate(recording) -> ShapeSeries``. The
recording is duck-typed (``t_s``, ``pressure_kpa``, ``channels``, ``sample_rate_hz``,
``measured_angle_rad``, ``length_m``): estimators never import drivers. Everything the
estimator needs to run (its clock, resampling, normalisation, window length, the
training pressure range for the out-of-distribution check) lives in the checkpoint.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from estimators.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from estimators.checkpoint import content_hash as _hash
from estimators.resampling import resample_to_rate

if TYPE_CHECKING:
    from estimators.lstm import ShapeLSTM
    from estimators.types import RecordingLike, ShapeModel, ShapeSeries

FROZEN_DIR = Path(__file__).resolve().parent / "frozen"
OUTPUT_MODELS: dict[str, tuple[str, ...]] = {
    "affine": ("q1", "q2"),
    "polynomial": ("c1", "c2", "c3"),
}


def shipped_names() -> list[str]:
    """Names of the checkpoints shipped in estimators/frozen/ (e.g. 'dragonskin-affine')."""
    return sorted(p.stem for p in FROZEN_DIR.glob("*.safetensors"))


def resolve(path_or_name: str | Path) -> Path:
    """A file path, or the name of a shipped checkpoint."""
    p = Path(path_or_name)
    if p.is_file():
        return p
    shipped = FROZEN_DIR / f"{path_or_name}.safetensors"
    if isinstance(path_or_name, str) and "/" not in path_or_name and shipped.is_file():
        return shipped
    raise ValueError(
        f"{path_or_name}: no such checkpoint file, nor a shipped estimator "
        f"(shipped: {', '.join(shipped_names()) or 'none'})"
    )


@dataclass(frozen=True)
class Prediction:
    """Raw network output on the estimator clock, in SI (rad for q, SI for c)."""

    t_s: NDArray[np.float64]  # (T,)
    values: NDArray[np.float64]  # (T, k) in the order of ``names``
    names: tuple[str, ...]
    out_of_distribution: bool
    ood_fraction: float  # share of steps with some channel far outside the training range


class FrozenEstimator:
    """A frozen shape estimator. Inference is deterministic; nothing here trains."""

    def __init__(self, checkpoint: Checkpoint) -> None:
        meta = checkpoint.metadata
        try:
            self.output_model: ShapeModel = meta["output_model"]  # checked below
            self.outputs: tuple[str, ...] = tuple(meta["outputs"])
            self.channels: tuple[str, ...] = tuple(meta["channels"])
            self.sample_rate_hz: float = float(meta["estimator_rate_hz"])
            self.window_steps: int = int(meta["window_steps"])
            self.hop_steps: int = int(meta["inference_hop_steps"])
            self.min_steps: int = int(meta["min_steps"])
            self.input_centering: str = meta["input_centering"]
            norm = meta["normalisation"]
            self._in_mean = np.asarray(norm["input_mean"], dtype=np.float64)
            self._in_std = np.asarray(norm["input_std"], dtype=np.float64)
            self._out_mean = np.asarray(norm["output_mean"], dtype=np.float64)
            self._out_std = np.asarray(norm["output_std"], dtype=np.float64)
            rng = meta["training_range_kpa"]
            self._range_min = np.asarray(rng["min"], dtype=np.float64)
            self._range_max = np.asarray(rng["max"], dtype=np.float64)
            self.ood_margin: float = float(meta["ood_margin"])
            med = meta["median_range_kpa"]
            self._median_min = np.asarray(med["min"], dtype=np.float64)
            self._median_max = np.asarray(med["max"], dtype=np.float64)
            self.ood_offset_kpa: float = float(meta["ood_offset_kpa"])
        except (KeyError, TypeError) as exc:
            raise ValueError(f"checkpoint metadata lacks or mangles field {exc}") from exc
        if (
            self.output_model not in OUTPUT_MODELS
            or self.outputs != OUTPUT_MODELS[self.output_model]
        ):
            raise ValueError(
                f"checkpoint output model {self.output_model!r} with outputs {self.outputs} "
                f"is not one this code knows ({OUTPUT_MODELS})"
            )
        k, c = len(self.outputs), len(self.channels)
        for name, arr, size in (
            ("input_mean", self._in_mean, c),
            ("input_std", self._in_std, c),
            ("output_mean", self._out_mean, k),
            ("output_std", self._out_std, k),
        ):
            if arr.shape != (size,):
                raise ValueError(
                    f"checkpoint normalisation {name} has shape {arr.shape}, expected ({size},)"
                )
        if self.input_centering not in ("none", "median"):
            raise ValueError(f"checkpoint input_centering {self.input_centering!r} unknown")
        self.checkpoint = checkpoint

    # -- construction ---------------------------------------------------------------
    @classmethod
    def load(cls, path_or_name: str | Path) -> FrozenEstimator:
        """Load a checkpoint file or a shipped estimator by name; verifies its hash."""
        path = resolve(path_or_name)
        est = cls(load_checkpoint(path))
        est.model  # noqa: B018 - build now so a mismatched file fails at load, not mid-run
        est.check_finite(str(path))
        return est

    def check_finite(self, where: str = "checkpoint") -> None:
        """Refuse weights that turn a plain input into NaN or inf (a valid hash says only
        that the file is as frozen, not that what was frozen works).

        The probe is one window of pressures at the middle of the training medians with a
        small ripple: well inside the range, so a sound network answers with finite values.
        """
        n = max(self.min_steps, self.window_steps)
        t = np.arange(n) / self.sample_rate_hz
        mid = (self._median_min + self._median_max) / 2.0
        ripple = 0.05 * (self._range_max - self._range_min) * np.sin(2 * np.pi * t)[:, None]
        pred = self.predict(t, mid[None, :] + ripple, self.sample_rate_hz, self.channels)
        if not np.all(np.isfinite(pred.values)):
            raise ValueError(
                f"{where}: the estimator's output is not finite (NaN or inf) on a plain "
                "input inside its training range: its weights are broken; refusing it"
            )

    def save(self, path: str | Path) -> str:
        """Write the checkpoint (bit-exact: the same tensors and metadata); returns its hash."""
        return save_checkpoint(path, self.checkpoint.tensors, self.checkpoint.metadata)

    def with_training_info(self, extra: dict[str, Any]) -> FrozenEstimator:
        """A copy whose metadata's ``training`` section also holds ``extra`` (new hash)."""
        meta = {**self.metadata, "training": {**self.metadata.get("training", {}), **extra}}
        tensors = self.checkpoint.tensors
        return FrozenEstimator(Checkpoint(tensors, meta, _hash(tensors, meta)))

    @property
    def content_hash(self) -> str:
        return self.checkpoint.content_hash

    @property
    def metadata(self) -> dict[str, Any]:
        return self.checkpoint.metadata

    @cached_property
    def model(self) -> ShapeLSTM:
        from estimators.lstm import Architecture, build_model

        arch = Architecture.from_dict(self.metadata["architecture"])
        if arch.n_inputs != len(self.channels) or arch.n_outputs != len(self.outputs):
            raise ValueError(
                f"checkpoint architecture {arch} does not match its channels {self.channels} "
                f"and outputs {self.outputs}"
            )
        return build_model(arch, self.checkpoint.tensors)

    # -- inference -------------------------------------------------------------------
    def preprocess(
        self,
        t_s: NDArray[np.float64],
        pressure_kpa: NDArray[np.float64],
        sample_rate_hz: float,
        channels: tuple[str, ...],
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Check the fit, resample onto the estimator clock, centre. Returns (t, p) in kPa."""
        channels = tuple(channels)
        if channels != self.channels:
            raise ValueError(
                f"recording channels {channels} do not match the estimator's {self.channels}"
            )
        p = np.asarray(pressure_kpa, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != len(self.channels):
            raise ValueError(f"pressure_kpa must be (n, {len(self.channels)}), got {p.shape}")
        t_e, p_e = resample_to_rate(np.asarray(t_s), p, float(sample_rate_hz), self.sample_rate_hz)
        if t_e.shape[0] < self.min_steps:
            raise ValueError(
                f"recording too short: {t_e.shape[0]} steps at {self.sample_rate_hz:g} Hz "
                f"({t_e.shape[0] / self.sample_rate_hz:.3g} s), the estimator needs "
                f"{self.min_steps} ({self.min_steps / self.sample_rate_hz:.3g} s)"
            )
        return t_e, p_e

    def _centre(self, p_e: NDArray[np.float64]) -> NDArray[np.float64]:
        if self.input_centering == "median":
            return p_e - np.median(p_e, axis=0, keepdims=True)
        return p_e

    def ood_fraction(self, p_e: NDArray[np.float64]) -> float:
        """Share of steps where a channel leaves the training range widened by the margin.

        Centring hides a constant offset from the network, so the recording's median is
        checked on its own: one further than ``ood_offset_kpa`` from every training
        recording's median (a leak, a blocked tube, another tentacle) makes every step far.
        """
        median = np.median(p_e, axis=0)
        lo_med = self._median_min - self.ood_offset_kpa
        hi_med = self._median_max + self.ood_offset_kpa
        if np.any((median < lo_med) | (median > hi_med)):
            return 1.0
        x = self._centre(p_e)
        span = self._range_max - self._range_min
        lo = self._range_min - self.ood_margin * span
        hi = self._range_max + self.ood_margin * span
        far = np.any((x < lo) | (x > hi), axis=1)
        return float(far.mean())

    def predict(
        self,
        t_s: NDArray[np.float64],
        pressure_kpa: NDArray[np.float64],
        sample_rate_hz: float,
        channels: tuple[str, ...],
    ) -> Prediction:
        from estimators.lstm import predict_sequence

        t_e, p_e = self.preprocess(t_s, pressure_kpa, sample_rate_hz, channels)
        x = ((self._centre(p_e) - self._in_mean) / self._in_std).astype(np.float32)
        y = predict_sequence(self.model, x, self.window_steps, self.hop_steps, threads=1)
        values = y.astype(np.float64) * self._out_std + self._out_mean
        frac = self.ood_fraction(p_e)
        return Prediction(t_e, values, self.outputs, frac > 0.0, frac)

    def estimate(self, recording: RecordingLike) -> ShapeSeries:
        """The shape over time on the estimator clock, flagged if the input is out of range."""
        from estimators.types import ShapeSeries

        trained_length = self.metadata.get("length_m")
        if trained_length is not None and not np.isclose(
            float(recording.length_m), float(trained_length), rtol=0.01
        ):
            raise ValueError(
                f"recording length_m {recording.length_m!r} m does not match the tentacle the "
                f"estimator was trained on ({trained_length} m)"
            )
        pred = self.predict(
            recording.t_s,
            recording.pressure_kpa,
            recording.sample_rate_hz,
            tuple(recording.channels),
        )
        base = np.interp(
            pred.t_s,
            np.asarray(recording.t_s),
            np.asarray(recording.measured_angle_rad, dtype=np.float64),
        )
        return ShapeSeries(
            t_s=pred.t_s,
            model=self.output_model,
            coords=pred.values,
            length_m=float(recording.length_m),
            base_angle_rad=base,
            out_of_distribution=pred.out_of_distribution,
            estimator_hash=self.content_hash,
        )

    def summary(self) -> dict[str, Any]:
        """What ``tentacle estimator info`` prints."""
        meta = self.metadata
        return {
            "content_hash": self.content_hash,
            "output_model": self.output_model,
            "outputs": list(self.outputs),
            "channels": list(self.channels),
            "estimator_rate_hz": self.sample_rate_hz,
            "window_steps": self.window_steps,
            "architecture": meta["architecture"],
            "material": meta.get("material"),
            "length_m": meta.get("length_m"),
            "training": meta.get("training", {}),
            "software_version": meta.get("software_version"),
        }
