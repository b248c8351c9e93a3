"""The foundation's own behaviour: waveform phase, calibration round trips, dataset files."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.calibration import LoadCellCalibration, PressureCalibration, ServoCalibration
from drivers.waveform import Waveform, triangle
from estimators.dataset import ShapeDataset, load_dataset, save_dataset
from tests.testing.cli import run_tentacle


def test_triangle_hits_its_corners() -> None:
    np.testing.assert_allclose(triangle([0, 0.25, 0.5, 0.75, 1.0]), [0, 1, 0, -1, 0], atol=1e-12)


def test_triangle_speed_is_four_a_f() -> None:
    w = Waveform(frequency_hz=2.0, amplitude_rad=0.3)
    t = np.linspace(0.01, 0.11, 11)  # inside the first rising quarter (0..0.125 s)
    slope = np.diff(w.angle(t)) / np.diff(t)
    np.testing.assert_allclose(slope, 4 * 0.3 * 2.0, rtol=1e-9)
    assert w.peak_speed_rad_s == pytest.approx(2.4)


@pytest.mark.parametrize("field,value", [("frequency_hz", 0.0), ("amplitude_rad", -1.0)])
def test_waveform_rejects_bad_values(field: str, value: float) -> None:
    kwargs = {"frequency_hz": 1.0, "amplitude_rad": 0.1, field: value}
    with pytest.raises(ValueError, match=field):
        Waveform(**kwargs)


def test_mpxh6115a_datasheet_points() -> None:
    # Datasheet: Vout = Vs (0.009 P - 0.095); at 101.325 kPa with Vs = 5 V, Vout = 4.0846 V.
    cal = PressureCalibration(adc_bits=12)
    counts = cal.to_counts(101.325)
    assert counts == round(4.0846 / 5.0 * 4095)
    assert cal.to_kpa(counts) == pytest.approx(101.325, abs=cal.kpa_per_count)


def test_load_cell_tare_and_scale() -> None:
    # 1000 counts per newton above a zero of 12345 counts, worked by hand.
    cal = LoadCellCalibration(counts_per_newton=1000.0)
    assert cal.to_counts([0.0, 0.5, -0.25], offset_counts=12345).tolist() == [12345, 12845, 12095]
    assert cal.tared(12345).to_newton([12345, 12845, 12095]) == pytest.approx([0.0, 0.5, -0.25])
    assert cal.to_newton([12845]) == pytest.approx([12.845])  # untared: the zero is counted


def test_servo_counts_are_a_quarter_turn_per_1024() -> None:
    cal = ServoCalibration()
    assert cal.to_rad(2048 + 1024) == pytest.approx(math.pi / 2)


@pytest.mark.parametrize(
    "convert,arg",
    [
        (lambda x: PressureCalibration().to_counts(x), "kpa"),
        (lambda x: LoadCellCalibration().to_counts(x, offset_counts=0.0), "newton"),
        (lambda x: ServoCalibration().to_counts(x), "rad"),
    ],
)
@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_non_finite_values_never_become_counts(convert, arg: str, bad: float) -> None:
    # Casting NaN to int32 yields an arbitrary count: the sim would stream it as data.
    with pytest.raises(ValueError, match=arg):
        convert([0.0, bad])


def _dataset(n: int = 50, m: int = 10) -> ShapeDataset:
    rng = np.random.default_rng(0)
    return ShapeDataset(
        sensor_t_s=np.arange(n) / 100.0,
        pressure_kpa=101 + rng.normal(size=(n, 3)),
        base_angle_rad=np.zeros(n),
        label_t_s=np.arange(m) / 60.0,
        label_q=rng.normal(size=(m, 2)),
        label_poly_c=rng.normal(size=(m, 3)),
        label_valid=np.ones(m, bool),
        length_m=0.22,
        material="dragonskin",
        sample_rate_hz=100.0,
        camera_fps=60.0,
        provenance={"generator": "test"},
    )


def test_dataset_round_trip_is_exact(tmp_path) -> None:
    ds = _dataset()
    path = save_dataset(ds, tmp_path / "d.npz")
    back = load_dataset(path)
    np.testing.assert_array_equal(back.pressure_kpa, ds.pressure_kpa)
    assert back.content_hash() == ds.content_hash()
    assert back.provenance == {"generator": "test"}


def test_dataset_rejects_wrong_shape() -> None:
    ds = _dataset()
    with pytest.raises(ValueError, match="label_q"):
        ShapeDataset(**{**ds.__dict__, "label_q": np.zeros((3, 2))})


def test_dataset_never_unpickles(tmp_path) -> None:
    bad = tmp_path / "evil.npz"
    np.savez(bad, sensor_t_s=np.array([object()], dtype=object))
    with pytest.raises(ValueError, match=r"evil\.npz"):
        load_dataset(bad)


def test_a_file_that_is_not_an_npz_is_named_as_such(tmp_path) -> None:
    from estimators.video.sensors import load_sensor_recording

    text = tmp_path / "notes.npz"
    text.write_text("pressure,angle\n101.3,0.0\n")
    for load in (load_dataset, load_sensor_recording):
        with pytest.raises(ValueError, match=r"notes\.npz: not a \.npz archive"):
            load(text)


def test_cli_bad_argument_exits_2() -> None:
    proc = run_tentacle("no-such-command")
    assert proc.returncode == 2
