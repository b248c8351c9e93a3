"""The twin as a rig: servo limits, sensors, determinism, ground truth, training recordings."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from drivers.calibration import RigCalibration
from drivers.sim import physics
from drivers.sim.dataset import make_training_dataset
from drivers.sim.presets import PRESETS
from drivers.sim.sensors import offset_drift
from drivers.sim.servo import servo_track
from drivers.sim.twin import Twin, TwinRun
from drivers.waveform import Waveform
from estimators.dataset import load_dataset
from estimators.shape import affine_centerline

# ---------------------------------------------------------------- the servo


def test_servo_lags_and_clips_when_asked_for_more_speed_than_it_has() -> None:
    # 30 deg at 6 Hz asks for 4*A*f = 12.6 rad/s; the servo has 10.5 rad/s.
    vmax, amax, rate = 10.5, 2500.0, 4000.0
    wave = Waveform(6.0, math.radians(30.0), warmup_cycles=2, measured_cycles=4)
    t = np.arange(round(wave.duration_s * rate)) / rate
    goal = wave.angle(t)
    theta, speed = servo_track(
        goal, 1.0 / rate, gain_per_s=250.0, max_speed_rad_s=vmax, max_accel_rad_s2=amax
    )
    assert np.max(np.abs(speed)) <= vmax * (1 + 1e-12)
    assert np.max(np.abs(np.diff(speed))) * rate <= amax * (1 + 1e-9)
    steady = t >= 2 / 6.0
    # Clipped: it cannot cover 4A per cycle at 10.5 rad/s, so it falls short of +-A.
    reached = 0.5 * np.ptp(theta[steady])
    assert reached < 0.9 * math.radians(30.0)
    assert reached <= vmax / (4 * 6.0) + 1e-9  # the most a speed-limited triangle can cover
    # Lags: the cross-correlation of goal and angle peaks at a positive delay.
    g = goal[steady] - goal[steady].mean()
    a = theta[steady] - theta[steady].mean()
    lags = np.arange(0, round(rate / 6.0 / 2))
    corr = [np.dot(g[: g.size - k], a[k:]) for k in lags]
    assert lags[int(np.argmax(corr))] / rate > 0.005


def test_servo_tracks_a_slow_wave_closely() -> None:
    rate = 1000.0
    wave = Waveform(1.0, math.radians(10.0), warmup_cycles=1, measured_cycles=2)
    t = np.arange(round(wave.duration_s * rate)) / rate
    goal = wave.angle(t)
    theta, _ = servo_track(
        goal, 1.0 / rate, gain_per_s=250.0, max_speed_rad_s=10.5, max_accel_rad_s2=2500.0
    )
    # Proportional loop: following a ramp of speed w lags by w/gain (0.7/250 rad/s -> 3 ms).
    assert np.max(np.abs(theta[1000:] - goal[1000:])) < 4.0 * 4 * math.radians(10) / 250.0
    assert abs(0.5 * np.ptp(theta[1000:]) - math.radians(10.0)) < math.radians(0.3)


def test_servo_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="goal_rad"):
        servo_track(
            np.array([0.0, np.nan]), 1e-3, gain_per_s=1, max_speed_rad_s=1, max_accel_rad_s2=1
        )
    with pytest.raises(ValueError, match="max_speed_rad_s"):
        servo_track(np.zeros(3), 1e-3, gain_per_s=1, max_speed_rad_s=0, max_accel_rad_s2=1)


# ---------------------------------------------------------------- a trial


@pytest.fixture(scope="module")
def trial() -> TwinRun:
    twin = Twin.from_preset("dragonskin", seed=3)
    wave = Waveform(1.28, math.radians(20.0), warmup_cycles=2, measured_cycles=3)
    return twin.run_waveform(wave, 1000.0, trial_index=4)


def test_run_is_bit_for_bit_deterministic_under_a_seed(trial: TwinRun) -> None:
    twin = Twin.from_preset("dragonskin", seed=3)
    again = twin.run_waveform(trial.waveform, 1000.0, trial_index=4)
    assert np.array_equal(again.pressure_counts, trial.pressure_counts)
    assert np.array_equal(again.load_counts, trial.load_counts)
    assert np.array_equal(again.servo_angle_rad, trial.servo_angle_rad)
    assert again.truth.twi == trial.truth.twi
    other_trial = twin.run_waveform(trial.waveform, 1000.0, trial_index=5)
    other_seed = Twin.from_preset("dragonskin", seed=4).run_waveform(trial.waveform, 1000.0, 4)
    # Same motion (the mechanics have no noise), different sensor noise.
    assert np.array_equal(other_trial.servo_angle_rad, trial.servo_angle_rad)
    assert not np.array_equal(other_trial.pressure_counts, trial.pressure_counts)
    assert not np.array_equal(other_seed.load_counts, trial.load_counts)


def test_streams_have_the_device_shapes_and_types(trial: TwinRun) -> None:
    n = trial.t_s.size
    assert n == round(trial.waveform.duration_s * 1000.0)
    np.testing.assert_allclose(np.diff(trial.t_s), 1e-3)
    assert trial.pressure_counts.shape == (n, 3) and trial.pressure_counts.dtype == np.int32
    assert trial.load_counts.shape == (n,) and trial.load_counts.dtype == np.int32
    np.testing.assert_allclose(trial.commanded_angle_rad, trial.waveform.angle(trial.t_s))


def test_pressures_sit_near_atmospheric_and_follow_root_bending(trial: TwinRun) -> None:
    cal = RigCalibration()
    kpa = cal.pressure.to_kpa(trial.pressure_counts)
    assert np.all((kpa > 95.0) & (kpa < 108.0))  # around 101 kPa, a few kPa of swing
    swing = np.ptp(kpa, axis=0)
    assert np.all(swing > 0.3) and np.all(swing < 10.0)
    # The host's conversion undoes the ADC to within one count.
    assert np.max(np.abs(kpa - trial.pressure_kpa)) <= cal.pressure.kpa_per_count
    # Boyle: the void on the side the root bends toward is squeezed, its pressure rises.
    # Void 0 sits 10 deg from +x, so bending toward +x (negative curvature) compresses it.
    root_bend = trial.joint_angles_rad[:, 0]
    assert np.corrcoef(root_bend, trial.pressure_kpa[:, 0])[0, 1] < -0.8


def test_a_zero_amplitude_wave_is_the_rest_signal() -> None:
    twin = Twin.from_preset("dragonskin", seed=1)
    rest = twin.run_waveform(Waveform(1.0, 0.0, warmup_cycles=0, measured_cycles=2))
    assert np.all(rest.servo_angle_rad == 0.0)
    assert np.all(rest.thrust_n == 0.0)
    cal = RigCalibration()
    kpa = cal.pressure.to_kpa(rest.pressure_counts)
    assert np.all(np.std(kpa, axis=0) < 0.1)  # noise and drift only
    # Tare: the rest reading's mean is the offset; thrust in newtons comes out near zero.
    tared = cal.load.tared(float(np.mean(rest.load_counts)))
    assert abs(np.mean(tared.to_newton(rest.load_counts))) < 1e-3


@pytest.mark.parametrize("smoothing_s", [0.0, 30.0])
def test_offset_drift_has_the_closed_form_covariance_of_a_lagged_ou_process(
    smoothing_s: float,
) -> None:
    # An OU process (rate a = 1/tau) through a first-order lag (rate b = 1/smoothing) has
    # the normalised autocovariance (b e^{-a d} - a e^{-b d}) / (b - a); the bare OU e^{-a d}.
    # So Var(x(t + d) - x(t)) = 2 std^2 (1 - rho(d)), and a stationary start gives std at
    # t = 0 as at the end.
    params = dataclasses.replace(PRESETS["dragonskin"], pressure_drift_smoothing_s=smoothing_s)
    std, a = params.pressure_drift_kpa, 1.0 / params.pressure_drift_time_s
    dt, n, runs = 0.01, 6001, 400
    draws = np.stack(
        [offset_drift(np.random.default_rng(k), n, dt, params) for k in range(runs)]
    )  # (runs, n, 3): 1,200 independent channels
    x = draws.transpose(1, 0, 2).reshape(n, -1)

    def rho(d: float) -> float:
        if smoothing_s == 0.0:
            return math.exp(-a * d)
        b = 1.0 / smoothing_s
        return (b * math.exp(-a * d) - a * math.exp(-b * d)) / (b - a)

    # sd of a sample sd over 1,200 draws is ~2%: 7% is a wide margin, 1.6 s and 60 s apart.
    assert np.std(x[0]) == pytest.approx(std, rel=0.07)
    assert np.std(x[-1]) == pytest.approx(std, rel=0.07)
    for steps in (160, 6000):
        expected = std * math.sqrt(2.0 * (1.0 - rho(steps * dt)))
        assert np.std(x[steps] - x[0]) == pytest.approx(expected, rel=0.07)


def test_load_cell_reads_the_mean_thrust_after_tare(trial: TwinRun) -> None:
    twin = Twin.from_preset("dragonskin", seed=3)
    cal = RigCalibration().load.tared(twin.load_offset_counts)
    newton = cal.to_newton(trial.load_counts)
    n = newton.size
    err = np.mean(newton) - np.mean(trial.thrust_n)
    assert abs(err) < 5 * twin.params.load_noise_n / math.sqrt(n) + 1.0 / cal.counts_per_newton


def test_ground_truth_fits_describe_the_true_centerline(trial: TwinRun) -> None:
    truth = trial.truth
    np.testing.assert_allclose(np.diff(truth.t_s), 1.0 / 60.0)
    twin = Twin.from_preset("dragonskin", seed=3)
    # The true chain at the camera instants (sample-aligned frames: every 50 ms is both).
    k = np.flatnonzero(np.isclose(np.mod(truth.t_s * 1000.0, 1.0), 0.0, atol=1e-6))[::3]
    idx = np.rint(truth.t_s[k] * 1000.0).astype(int)
    phi = trial.joint_angles_rad.cumsum(axis=1)  # root-frame link angles
    pts = physics.centerline(twin.chain.lengths, phi[idx])[:, 1:, :]
    s = np.arange(1, twin.chain.n + 1) / twin.chain.n
    fit = affine_centerline(truth.q[k], s, twin.params.length_m)
    err = np.linalg.norm(fit - pts, axis=-1)
    # Two parameters describe the body to about the paper's reconstruction error (its
    # affine tip error was 6 mm on 220 mm), far below the body's own excursion.
    assert np.max(err) < 0.02 * twin.params.length_m
    assert np.sqrt(np.mean(err**2)) < 0.005 * twin.params.length_m
    assert np.max(np.abs(pts[:, -1, 0])) > 10 * np.max(err)
    assert 0.0 <= truth.twi <= 1.0 and truth.tip_deflection_rad > 0.0


def test_true_metrics_match_the_trial_truth() -> None:
    twin = Twin.from_preset("dragonskin")
    wave = Waveform(1.6, math.radians(15.0), warmup_cycles=2, measured_cycles=3)
    run = twin.run_waveform(wave)
    m = twin.true_metrics(1.6, math.radians(15.0), warmup_cycles=2, measured_cycles=3)
    assert m["twi"] == pytest.approx(run.truth.twi, abs=1e-12)
    assert m["thrust_mean"] == pytest.approx(run.truth.thrust_mean_n, abs=1e-12)


def test_twin_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="material"):
        Twin.from_preset("rubber")
    with pytest.raises(ValueError, match="seed"):
        Twin.from_preset("dragonskin", seed=-1)
    with pytest.raises(ValueError, match="sample_rate_hz"):
        Twin.from_preset("dragonskin").run_waveform(Waveform(1.0, 0.1), sample_rate_hz=0.0)
    with pytest.raises(ValueError, match="drag_coefficient"):
        Twin.from_preset("dragonskin", drag_coefficient=-1.0)


# ---------------------------------------------------------------- recordings


@pytest.fixture(scope="module")
def recording():
    return make_training_dataset("ecoflex", 12.0, seed=7)


def test_training_recording_follows_the_papers_recipe(recording) -> None:
    ds = recording
    assert ds.material == "ecoflex" and ds.duration_s == pytest.approx(12.0, abs=2e-3)
    assert np.max(np.abs(ds.base_angle_rad)) <= math.radians(30.0) + 0.01
    assert np.max(np.abs(ds.base_angle_rad)) > math.radians(10.0)
    # Commanded shaft speed stays in 12..80 RPM (the servo's own speed is what it plays).
    from drivers.sim.dataset import random_command

    cmd, speed = random_command(12.0, 1000.0, np.random.default_rng(1))
    rpm = speed * 60 / (2 * math.pi)
    assert rpm.min() >= 12.0 - 1e-9 and rpm.max() <= 80.0 + 1e-9
    shaft = np.abs(np.diff(cmd)) * 1000.0 * 60 / (2 * math.pi)
    assert np.percentile(shaft, 99) <= 80.0 + 1e-6
    np.testing.assert_allclose(np.diff(ds.label_t_s), 1 / 60.0)
    assert ds.provenance["seed"] == 7 and ds.provenance["kind"] == "train"
    assert ds.provenance["generator"] == "drivers.sim.dataset.make_training_dataset"


def test_recordings_are_deterministic_and_test_differs_from_train(recording, tmp_path) -> None:
    again = make_training_dataset("ecoflex", 12.0, seed=7)
    assert again.content_hash() == recording.content_hash()
    test = make_training_dataset("ecoflex", 12.0, seed=7, kind="test")
    assert not np.array_equal(test.base_angle_rad, recording.base_angle_rad)
    from estimators.dataset import save_dataset

    path = save_dataset(recording, tmp_path / "rec.npz")
    assert load_dataset(path).content_hash() == recording.content_hash()


# ---------------------------------------------------------------- the CLI


def _cli():
    from orchestrator.cli import app

    return app


def test_cli_sweep_prints_one_json_document() -> None:
    result = CliRunner().invoke(
        _cli(), ["twin", "sweep", "--amplitudes", "10", "20", "--ratios", "0.4:0.6:0.2", "--json"]
    )
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    rows = doc["rows"]
    assert [(r["amplitude_deg"], r["ratio"]) for r in rows] == [
        (10.0, 0.4),
        (10.0, 0.6),
        (20.0, 0.4),
        (20.0, 0.6),
    ]
    for r in rows:
        assert r["frequency_hz"] == pytest.approx(r["ratio"] * 3.2)
        assert set(r) >= {"twi", "tip_deflection", "thrust_mean"}


@pytest.mark.parametrize(
    "args",
    [
        ["twin", "sweep", "--ratios", "1.5:0.1:0.1"],
        ["twin", "sweep", "--ratios", "abc"],
        ["twin", "sweep", "--amplitudes", "ten"],
        ["twin", "sweep", "--material", "rubber"],
        ["twin", "dataset", "--out", "/no/such/folder/x.npz"],
        ["twin", "dataset", "--out", "x.npz", "--duration", "-3"],
    ],
)
def test_cli_bad_input_exits_2_with_a_message(args: list[str]) -> None:
    from orchestrator.cli import main

    with pytest.raises(SystemExit) as exc:
        main(args)
    assert exc.value.code == 2


def test_cli_dataset_writes_a_loadable_file(tmp_path) -> None:
    out = tmp_path / "short.npz"
    result = CliRunner().invoke(
        _cli(), ["twin", "dataset", "--duration", "3", "--seed", "2", "--out", str(out), "--json"]
    )
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    ds = load_dataset(out)
    assert summary["content_hash"] == ds.content_hash()
    assert ds.material == "dragonskin" and ds.provenance["seed"] == 2
