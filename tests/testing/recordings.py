"""Made-up recordings and shape series for the store's tests (shapes and dtypes as a trial
stores them; the values are random, from a seed), and a twin's trial as a rig's host
stores it (``rig_recording``)."""

from __future__ import annotations

from typing import Any

import numpy as np

from drivers.recording import GroundTruth, Recording, RecordingQuality
from drivers.waveform import Waveform


def make_recording(n: int = 200, *, truth: bool = True, seed: int = 0) -> Recording:
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 500.0
    wave = Waveform(frequency_hz=2.0, amplitude_rad=0.35, warmup_cycles=1, measured_cycles=2)
    gt = (
        GroundTruth(
            t_s=np.arange(12) / 60.0,
            q=rng.normal(size=(12, 2)),
            poly_c=rng.normal(size=(12, 3)),
            base_angle_rad=rng.normal(size=12),
            twi=0.61,
            tip_deflection_rad=0.27,
            thrust_mean_n=0.031,
        )
        if truth
        else None
    )
    return Recording(
        t_s=t,
        commanded_angle_rad=wave.angle(t),
        measured_angle_rad=wave.angle(t) + rng.normal(scale=1e-3, size=n),
        pressure_kpa=101.3 + rng.normal(size=(n, 3)),
        thrust_n=rng.normal(scale=0.01, size=n),
        pressure_counts=rng.integers(0, 4096, size=(n, 3)).astype(np.int32),
        load_counts=rng.integers(-(2**23), 2**23, size=n).astype(np.int32),
        sample_rate_hz=500.0,
        waveform=wave,
        quality=RecordingQuality(
            frames_expected=n + 3, frames_received=n, frames_dropped=3, crc_errors=2, resyncs=1
        ),
        truth=gt,
        source="sim://dragonskin?seed=1",
    )


class Shape:
    """A shape series as the estimator returns it (duck-typed: arrays plus metadata)."""

    def __init__(self, n: int = 50) -> None:
        self.t_s = np.linspace(0.0, 1.0, n)
        self.q = np.stack([np.sin(self.t_s), np.cos(self.t_s)], axis=1)
        self.model = "affine"


def rig_recording(twin: Any, wave: Waveform, trial: int, fs: float = 1000.0) -> Recording:
    """``wave`` played on ``twin`` (a drivers.sim.twin.Twin) as the rig's host stores it:
    the servo's encoder angle, the load cell tared at the twin's zero, the pressures
    converted from the ADC counts (the truth left out: a real rig has none)."""
    t = np.arange(round(wave.duration_s * fs)) / fs
    cmd = wave.angle(t)
    servo, phi, _dphi, thrust = twin.simulate(cmd, fs)
    _kpa, p_counts, load_counts, _theta = twin.sensor_streams(servo, phi, thrust, fs, trial)
    cal = twin.calibration
    return Recording(
        t_s=t,
        commanded_angle_rad=cmd,
        measured_angle_rad=cal.servo.to_rad(cal.servo.to_counts(servo)),
        pressure_kpa=cal.pressure.to_kpa(p_counts),
        thrust_n=cal.load.tared(twin.load_offset_counts).to_newton(load_counts),
        pressure_counts=p_counts,
        load_counts=load_counts,
        sample_rate_hz=fs,
        waveform=wave,
    )
