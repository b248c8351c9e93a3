"""A new tentacle's pipeline, each one command: ``rig record`` -> ``label`` -> ``estimator
train`` -> ``estimator evaluate`` (issue 29).

The rig is the twin's simulated firmware (protocol v2: its sync LED flashes at samples 0,
N, 2N, ... and is flagged in DATA). The video is rendered by the synthetic camera
(estimators/video/render.py, not the labeller) from the twin's own ground truth: the same
twin, seed and trial index reproduce what the device played, so the truth is known sample
for sample. The session's waves sit on the camera's timeline with rests between them that
the labeller is not told; it must find each wave's clock offset from the LED alone.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import yaml

from drivers.sim.twin import Twin, TwinRun
from drivers.waveform import Waveform
from estimators.video.calibration import calibration_from_dict
from estimators.video.render import RenderOptions, render_affine_frames
from tests.testing.cli import run_tentacle

pytestmark = pytest.mark.slow
FPS, RATE, SYNC_EVERY = 60.0, 500, 53  # a flash every 6.36 frames: every sub-frame phase
GAPS_S = (0.41, 0.57, 0.33)  # camera time before each wave: rests the labeller is not told
LED_PX, LED_RADIUS = (40.0, 40.0), 5.0
CAMERA = {"root_px": [320, 60], "mm_per_px": 1.0, "fps": FPS}
PLAN: dict[str, Any] = {
    "name": "pipeline",
    "material": "dragonskin",
    "sample_rate_hz": RATE,
    "sync_every": SYNC_EVERY,
    "rest_s": 0.25,
    "waves": [
        {"frequency_hz": 1.4, "amplitude_deg": 22, "cycles": 4},
        {"frequency_hz": 2.3, "amplitude_deg": 15, "cycles": 6},
        {"frequency_hz": 0.8, "amplitude_deg": 28, "cycles": 2},
    ],
}


def _truth(index: int, wave: dict[str, float]) -> TwinRun:
    """The twin's own run of the wave the device played as trial ``index``."""
    form = Waveform(
        wave["frequency_hz"], math.radians(wave["amplitude_deg"]), 0.0,
        warmup_cycles=0, measured_cycles=int(wave["cycles"]),
    )  # fmt: skip
    return Twin.from_preset("dragonskin", seed=1).run_waveform(form, RATE, trial_index=index)


def _film(session: Path, frames_dir: Path) -> list[float]:
    """Render the session: each wave's truth on its stretch of the camera's timeline, the
    LED lit for the share of each frame's exposure its flagged samples took. Returns each
    wave's camera start (so the true offset of wave w is minus that)."""
    document = json.loads((session / "session.json").read_text())
    cal = calibration_from_dict(CAMERA)
    opt = RenderOptions(width_px=640, height_px=360, noise_sigma=1.0)
    starts, q_parts, angle_parts, flashes = [], [], [], []
    cursor = 0.0
    for w, entry in enumerate(document["waves"]):
        run = _truth(w, PLAN["waves"][w])
        cursor += GAPS_S[w]
        starts.append(cursor)
        duration = run.t_s[-1] + 1.0 / RATE
        t_cam = np.arange(math.ceil(cursor * FPS), math.floor((cursor + duration) * FPS)) / FPS
        t_dev = t_cam - cursor
        truth = run.truth
        q_parts.append(
            np.column_stack([np.interp(t_dev, truth.t_s, truth.q[:, j]) for j in (0, 1)])
        )
        angle_parts.append(np.interp(t_dev, run.t_s, run.servo_angle_rad))
        every = entry["sync_every"]  # the wave's own period (rig record varies it)
        assert every == SYNC_EVERY + w
        flashes.append(cursor + run.t_s[::every])  # the device's flagged samples
        assert entry["sync_flashes"] == len(run.t_s[::every])
        cursor += duration
    total = math.ceil((cursor + 0.3) * FPS)
    q = np.zeros((total, 2))
    angle = np.zeros(total)
    for w, start in enumerate(starts):
        first = math.ceil(start * FPS)
        q[first : first + len(q_parts[w])] = q_parts[w]
        angle[first : first + len(angle_parts[w])] = angle_parts[w]
    frames = render_affine_frames(q, angle, cal, opt, seed=3)
    lit = np.concatenate(flashes)
    frames_dir.mkdir()
    for k, frame in enumerate(frames):
        # The share of frame k's exposure (centred on k/fps) that the LED was lit.
        share = np.sum(np.abs(lit - k / FPS) <= 0.5 / FPS) * (1.0 / RATE) * FPS
        level = int(30 + 225 * min(1.0, 4 * share))
        cv2.circle(frame, (int(LED_PX[0]), int(LED_PX[1])), int(LED_RADIUS) + 2, (30, 30, 30), -1)
        cv2.circle(frame, (int(LED_PX[0]), int(LED_PX[1])), int(LED_RADIUS), (level,) * 3, -1)
        cv2.imwrite(str(frames_dir / f"f{k:05d}.png"), frame)
    return starts


def test_record_label_train_evaluate_each_one_command(tmp_path: Path) -> None:
    plan = tmp_path / "plan.yaml"
    plan.write_text(yaml.safe_dump(PLAN))
    session = tmp_path / "session"
    rec = run_tentacle(
        "rig", "record", str(plan), "--port", "sim://dragonskin?seed=1", "--out", str(session),
        "--json",
    )  # fmt: skip
    assert rec.returncode == 0, rec.stderr[-3000:]
    assert all(w["valid"] for w in json.loads(rec.stdout)["waves"])
    starts = _film(session, tmp_path / "frames")
    camera = tmp_path / "camera.yaml"
    camera.write_text(yaml.safe_dump({**CAMERA, "sync_led_px": list(LED_PX)}))
    labels = tmp_path / "labels"
    done = run_tentacle(
        "label", str(tmp_path / "frames"), "--calibration", str(camera),
        "--recording", str(session), "--out", str(labels), "--material", "dragonskin", "--json",
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    waves = json.loads(done.stdout)["waves"]
    for w, (wave, start) in enumerate(zip(waves, starts, strict=True)):
        assert wave["sync"]["method"] == "led"
        # Each wave found on the camera's timeline by its flashes alone: within a third of a
        # frame (the flashes' exposure windows intersect to that).
        assert abs(wave["sync"]["offset_s"] - (-start)) < (1 / 3) / FPS, w
        assert (
            wave["labels_in_recording"]
            >= 0.9 * (PLAN["waves"][w]["cycles"] / PLAN["waves"][w]["frequency_hz"]) * FPS
        )
    files = sorted(str(p) for p in labels.glob("wave-*.npz"))
    assert len(files) == 3
    model = tmp_path / "mine.safetensors"
    trained = run_tentacle(
        "estimator", "train", *files, "--out", str(model), "--epochs", "2", "--json"
    )
    assert trained.returncode == 0, trained.stderr[-3000:]
    evaluated = run_tentacle("estimator", "evaluate", str(model), files[0], "--json")
    assert evaluated.returncode == 0, evaluated.stderr[-3000:]
