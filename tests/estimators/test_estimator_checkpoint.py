"""Frozen means frozen: round trips are bit-exact, tampered or foreign files are refused."""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import numpy as np
import pytest

from estimators.checkpoint import load_checkpoint, save_checkpoint
from estimators.estimator import FrozenEstimator
from estimators.training import train_estimator
from tests.testing.estimator_data import make_dataset, small_training

TINY = small_training(2, 6)


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[FrozenEstimator, Path]:
    est = train_estimator([make_dataset(12.0, seed=5)], TINY, progress=False).estimator
    path = tmp_path_factory.mktemp("ckpt") / "tiny.safetensors"
    est.save(path)
    return est, path


def test_round_trip_is_bit_exact(trained: tuple[FrozenEstimator, Path], tmp_path: Path) -> None:
    est, path = trained
    loaded = FrozenEstimator.load(path)
    assert loaded.content_hash == est.content_hash
    for name, tensor in est.checkpoint.tensors.items():
        assert tensor.tobytes() == loaded.checkpoint.tensors[name].tobytes()
    again = tmp_path / "again.safetensors"
    loaded.save(again)
    assert again.read_bytes() == path.read_bytes()
    test = make_dataset(6.0, seed=9)
    args = (test.sensor_t_s, test.pressure_kpa, test.sample_rate_hz, test.channels)
    a, b = est.predict(*args), loaded.predict(*args)
    assert a.values.tobytes() == b.values.tobytes()  # deterministic inference
    assert a.values.tobytes() == loaded.predict(*args).values.tobytes()


def _tensor_region(blob: bytes) -> int:
    return 8 + int.from_bytes(blob[:8], "little")


def test_flipped_tensor_byte_is_refused(
    trained: tuple[FrozenEstimator, Path], tmp_path: Path
) -> None:
    _, path = trained
    blob = bytearray(path.read_bytes())
    blob[_tensor_region(bytes(blob)) + 37] ^= 0x01
    bad = tmp_path / "flipped.safetensors"
    bad.write_bytes(bytes(blob))
    with pytest.raises(ValueError, match="content hash mismatch"):
        FrozenEstimator.load(bad)


def test_edited_metadata_is_refused(trained: tuple[FrozenEstimator, Path], tmp_path: Path) -> None:
    _, path = trained
    blob = path.read_bytes()
    # Same length, still valid JSON: only the hash can tell.
    edited = blob.replace(b'\\"ood_margin\\":0.5', b'\\"ood_margin\\":9.5', 1)
    assert edited != blob
    bad = tmp_path / "edited.safetensors"
    bad.write_bytes(edited)
    with pytest.raises(ValueError, match="content hash mismatch"):
        FrozenEstimator.load(bad)


def test_truncated_or_foreign_files_are_refused(
    trained: tuple[FrozenEstimator, Path], tmp_path: Path
) -> None:
    _, path = trained
    cut = tmp_path / "cut.safetensors"
    cut.write_bytes(path.read_bytes()[:-100])
    with pytest.raises(ValueError, match="not a safetensors checkpoint"):
        FrozenEstimator.load(cut)
    text = tmp_path / "notes.safetensors"
    text.write_text("hello")
    with pytest.raises(ValueError, match="not a safetensors checkpoint"):
        FrozenEstimator.load(text)
    with pytest.raises(ValueError, match="no such checkpoint"):
        FrozenEstimator.load(tmp_path / "absent.safetensors")


class _Payload:
    """Unpickling this would create a file: proof of code execution."""

    def __init__(self, target: Path) -> None:
        self.target = target

    def __reduce__(self) -> tuple[object, tuple[str]]:
        return (Path.touch, (str(self.target),))  # type: ignore[return-value]


def test_pickle_payload_cannot_execute_on_load(tmp_path: Path) -> None:
    sentinel = tmp_path / "pwned"
    evil = tmp_path / "evil.safetensors"
    evil.write_bytes(pickle.dumps({"weights": _Payload(sentinel)}))
    with pytest.raises(ValueError, match="not a safetensors checkpoint"):
        FrozenEstimator.load(evil)
    assert not sentinel.exists()


def test_mismatched_architecture_is_refused(
    trained: tuple[FrozenEstimator, Path], tmp_path: Path
) -> None:
    est, _ = trained
    meta = json.loads(json.dumps(est.metadata))
    meta["architecture"]["hidden_size"] = 7  # tensors are for 6: a consistent hash, wrong net
    path = tmp_path / "wrong-arch.safetensors"
    save_checkpoint(path, est.checkpoint.tensors, meta)
    load_checkpoint(path)  # the file itself is genuine ...
    with pytest.raises(ValueError, match="shape"):
        FrozenEstimator.load(path)  # ... but it does not rebuild the network it claims


def test_mismatched_output_model_is_refused(
    trained: tuple[FrozenEstimator, Path], tmp_path: Path
) -> None:
    est, _ = trained
    meta = json.loads(json.dumps(est.metadata))
    meta["output_model"] = "polynomial"  # outputs still q1, q2
    path = tmp_path / "wrong-model.safetensors"
    save_checkpoint(path, est.checkpoint.tensors, meta)
    with pytest.raises(ValueError, match="output model"):
        FrozenEstimator.load(path)


def test_recordings_that_do_not_fit_are_refused(trained: tuple[FrozenEstimator, Path]) -> None:
    est, _ = trained
    d = make_dataset(4.0, seed=3)
    with pytest.raises(ValueError, match="channels"):
        est.predict(d.sensor_t_s, d.pressure_kpa, 1000.0, ("p1", "p2", "p4"))
    with pytest.raises(ValueError, match="pressure_kpa"):
        est.predict(d.sensor_t_s, d.pressure_kpa[:, :2], 1000.0, ("p1", "p2", "p3"))
    with pytest.raises(ValueError, match="too short"):
        est.predict(d.sensor_t_s[:400], d.pressure_kpa[:400], 1000.0, d.channels)
    t60 = np.arange(300) / 60.0
    with pytest.raises(ValueError, match="cannot be resampled"):
        est.predict(t60, np.full((300, 3), 101.3), 60.0, d.channels)


def test_out_of_distribution_flag(trained: tuple[FrozenEstimator, Path]) -> None:
    est, _ = trained
    d = make_dataset(6.0, seed=11)  # same process, other seed: in range
    args = (d.sensor_t_s, d.pressure_kpa, d.sample_rate_hz, d.channels)
    assert not est.predict(*args).out_of_distribution
    # Swings eight times wider than any in training: far outside the centred range.
    wide = d.pressure_kpa.mean(axis=0) + 8.0 * (d.pressure_kpa - d.pressure_kpa.mean(axis=0))
    pred = est.predict(d.sensor_t_s, wide, d.sample_rate_hz, d.channels)
    assert pred.out_of_distribution and 0.05 < pred.ood_fraction < 1.0
    # A whole channel 15 kPa off (centring would hide it from the network): flagged too.
    far = d.pressure_kpa.copy()
    far[:, 2] += 15.0
    pred = est.predict(d.sensor_t_s, far, d.sample_rate_hz, d.channels)
    assert pred.out_of_distribution and pred.ood_fraction == 1.0


def test_estimate_returns_a_shape_series_on_the_estimator_clock(
    trained: tuple[FrozenEstimator, Path],
) -> None:
    from types import SimpleNamespace

    from estimators.types import ShapeSeries

    est, _ = trained
    d = make_dataset(5.0, seed=12)
    angle = 0.3 * np.sin(2 * np.pi * 0.7 * d.sensor_t_s)
    rec = SimpleNamespace(
        t_s=d.sensor_t_s,
        pressure_kpa=d.pressure_kpa,
        channels=d.channels,
        sample_rate_hz=1000.0,
        measured_angle_rad=angle,
        length_m=0.22,
    )
    shape = est.estimate(rec)
    assert isinstance(shape, ShapeSeries) and shape.model == "affine"
    np.testing.assert_allclose(np.diff(shape.t_s), 0.01, atol=1e-12)
    assert shape.coords.shape == (shape.t_s.size, 2)
    np.testing.assert_allclose(
        shape.base_angle_rad, 0.3 * np.sin(2 * np.pi * 0.7 * shape.t_s), atol=1e-4
    )
    assert shape.estimator_hash == est.content_hash and not shape.out_of_distribution
    rec.length_m = 0.30
    with pytest.raises(ValueError, match="length_m"):
        est.estimate(rec)
