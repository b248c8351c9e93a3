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

import numpy as np
import pytest
import yaml

from drivers.sim.twin import Twin, TwinRun
from drivers.waveform import Waveform
from tests.testing.cli import run_tentacle
from tests.testing.session_video import LED_PX, FilmedWave, film, flashes

pytestmark = pytest.mark.slow
FPS, RATE, SYNC_EVERY = 60.0, 500, 53  # a flash every 6.36 frames: every sub-frame phase
GAPS_S = (0.41, 0.57, 0.33)  # camera time before each wave: rests the labeller is not told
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
    """Render the session from each wave's truth; each wave's camera start (so the true
    offset of wave w is minus that)."""
    document = json.loads((session / "session.json").read_text())
    waves = []
    for w, entry in enumerate(document["waves"]):
        run = _truth(w, PLAN["waves"][w])
        every = entry["sync_every"]  # the wave's own period (rig record varies it)
        assert every == SYNC_EVERY + w
        lit = flashes(run.t_s.size, every, RATE)  # the device's flagged samples
        assert entry["sync_flashes"] == len(lit)
        assert np.allclose(lit, run.t_s[::every])
        truth = run.truth
        duration = run.t_s[-1] + 1.0 / RATE
        waves.append(FilmedWave(truth.t_s, truth.q, run.t_s, run.servo_angle_rad, lit, duration))
    return film(waves, list(GAPS_S), CAMERA, frames_dir, RATE)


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
