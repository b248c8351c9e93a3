"""Labelling the twin's motion: physically plausible shapes, the twin's own sensor stream.

The twin (drivers.sim) runs the paper's training motion (amplitude randomised every cycle,
speed varying) on the soft Ecoflex tentacle, whose affine labels reach |q2| ~ 6-7 rad. Its
camera labels and servo angle are rendered into 1280x720 frames, with the camera 0.137 s
behind the device; the pipeline must label every frame, recover the twin's q (measured on
this 3 s run with the twin's presets of the time: rms 0.013 / 0.049 rad, max 0.033 / 0.132
rad) and the offset (measured: 0.006 frame).
"""

from __future__ import annotations

import numpy as np
import pytest

from drivers.sim.dataset import make_training_dataset
from estimators.video.assemble import label_recording
from estimators.video.calibration import calibration_from_dict
from estimators.video.render import render_affine_frames
from estimators.video.sensors import SensorRecording

pytestmark = pytest.mark.slow  # a twin run plus ~150 rendered HD frames: ~10 s idle

FPS, OFFSET_S = 60.0, 0.137


def test_twin_motion_is_labelled_and_synchronised() -> None:
    ds = make_training_dataset("ecoflex", 3.0, seed=1)
    t_dev = np.arange(int((ds.sensor_t_s[-1] - OFFSET_S) * FPS)) / FPS + OFFSET_S
    q = np.column_stack([np.interp(t_dev, ds.label_t_s, ds.label_q[:, j]) for j in range(2)])
    angle = np.interp(t_dev, ds.sensor_t_s, ds.base_angle_rad)
    assert np.abs(q[:, 1]).max() > 3.0  # a strongly bent body, not a gentle test
    # Root 120 mm below the top edge: a curled soft body may rise above its root.
    cal = calibration_from_dict({"root_px": [640, 240], "mm_per_px": 0.5})
    frames = render_affine_frames(q, angle, cal, seed=2)
    rec = SensorRecording(ds.sensor_t_s, ds.pressure_kpa, ds.base_angle_rad, ds.sample_rate_hz)
    run = label_recording(frames, cal, rec, FPS, material="ecoflex")
    assert run.labels.summary()["flagged"] == 0
    err = np.abs(run.labels.q - q)
    assert err[:, 0].max() <= 0.06
    assert err[:, 1].max() <= 0.25
    assert abs(run.sync.offset_s - OFFSET_S) < 0.05 / FPS
    np.testing.assert_allclose(run.dataset.label_t_s, t_dev - OFFSET_S + run.sync.offset_s)
