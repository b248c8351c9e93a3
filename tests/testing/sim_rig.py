"""The ``sim://`` rig beside its twin: one seed, one trial index and one waveform, and the
check that every sample the driver hands back is the twin's own sample at that index.

The independent truth is the twin: for the same seed, waveform and trial index,
``Twin.run_waveform`` gives the arrays the device had to send.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from drivers.calibration import LoadCellCalibration, RigCalibration
from drivers.recording import Recording
from drivers.rig import RigSettings, SerialRig
from drivers.sim.twin import Twin, TwinRun
from drivers.waveform import Waveform

SEED = 3
TRIAL = 4
RATE = 1000.0
# float32-exact values, so the wave the device decodes is the wave the reference plays.
WAVE = Waveform(2.0, 0.25, 0.125, warmup_cycles=1, measured_cycles=2)  # 1.5 s of samples


def calibration(twin: Twin) -> RigCalibration:
    """The rig's calibration with a load-cell zero measured beforehand (no tare needed)."""
    return RigCalibration(load=LoadCellCalibration(offset_counts=twin.load_offset_counts))


def open_rig(twin: Twin, query: str = "", **settings: Any) -> SerialRig:
    url = f"sim://dragonskin?seed={SEED}" + (f"&{query}" if query else "")
    return SerialRig(url, calibration(twin), settings=RigSettings(**settings))


def assert_samples_are_the_twins(rec: Recording, ref: TwinRun, twin: Twin) -> np.ndarray:
    """Every received sample equals the twin's sample at its index; returns the indices."""
    k = np.rint(rec.t_s * RATE).astype(np.int64)
    np.testing.assert_allclose(rec.t_s, k / RATE, atol=1e-9)
    assert np.all(np.diff(k) > 0)
    np.testing.assert_array_equal(rec.pressure_counts, ref.pressure_counts[k])
    np.testing.assert_array_equal(rec.load_counts, ref.load_counts[k])
    servo = twin.calibration.servo
    np.testing.assert_array_equal(
        rec.measured_angle_rad, servo.to_rad(servo.to_counts(ref.servo_angle_rad[k]))
    )
    np.testing.assert_allclose(rec.commanded_angle_rad, WAVE.angle(k / RATE), atol=math.pi / 4096)
    return k
