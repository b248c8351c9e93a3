"""Video labelling end to end on synthetic frames of known shape (issue 8's "Must show").

The frames are rendered from the paper's affine model (estimators.shape.affine_centerline)
at 1280x720, 0.5 mm/px, with blur, sensor noise, uneven lighting and bubbles; the servo
follows a triangle wave whose amplitude changes every cycle; the camera's clock runs 0.137 s
behind the device's and its frame is turned 0.02 rad from the servo's zero. Broken frames:
a bubble merged with the body's side (30), a bubble away from it (60, must stay valid), the
body swung out of the image (90), an empty frame (100), a glare stripe cutting the body in
two (110), a specular streak along one edge that eats 9 % of the silhouette (115).

Documented accuracy (docs/labelling.md), asserted here with a margin: with the root angle
from the synchronised servo, |q1 - true| <= 0.03 rad and |q2 - true| <= 0.12 rad on every
valid frame (measured: rms 0.008 / 0.025, max 0.017 / 0.057); with the root angle from the
video alone, <= 0.12 / 0.25 (measured rms 0.020 / 0.048, max 0.081 / 0.167). The clock
offset is recovered within 0.05 frame (measured: 0.017 frame).
"""

from __future__ import annotations

import json
from dataclasses import replace

import cv2
import numpy as np
import pytest

from drivers.waveform import triangle
from estimators.dataset import load_dataset, save_dataset
from estimators.shape import affine_centerline
from estimators.video.assemble import label_recording
from estimators.video.calibration import calibration_from_dict
from estimators.video.pipeline import (
    AREA_JUMP,
    BLOB_MERGED,
    LENGTH_MISMATCH,
    fit,
)
from estimators.video.render import Bubble, render_affine_frames, render_frame
from estimators.video.segmentation import NO_TENTACLE, TOUCHES_EDGE
from estimators.video.sensors import SensorRecording, save_sensor_recording

# Rendering 120 HD frames and labelling them takes ~10 s on two idle cores: all slow.
pytestmark = pytest.mark.slow

FPS, OFFSET_S, N_FRAMES, CAMERA_TILT = 60.0, 0.137, 120, 0.02
BROKEN = {
    30: BLOB_MERGED,
    90: TOUCHES_EDGE,
    100: NO_TENTACLE,
    110: LENGTH_MISMATCH,
    115: AREA_JUMP,
}
S = np.linspace(0.0, 1.0, 200)


class Scene:
    def __init__(self) -> None:
        self.cal = calibration_from_dict({"root_px": [420, 80], "mm_per_px": 0.5, "fps": FPS})
        self.td = np.arange(0.0, 3.0, 1e-3)
        amp = np.random.default_rng(11).uniform(0.15, 0.4, 8)
        self.servo = amp[np.floor(self.td * 1.5).astype(int)] * triangle(1.5 * self.td)
        t_dev = np.arange(N_FRAMES) / FPS + OFFSET_S
        w = 2 * np.pi * 1.5
        # The body lags the root: a smooth two-mode motion of the affine coordinates.
        self.q = np.column_stack([0.9 * np.sin(w * t_dev - 1.0), -1.4 * np.sin(w * t_dev - 2.0)])
        self.angle = np.interp(t_dev, self.td, self.servo) + CAMERA_TILT
        self.angle[90], self.q[90] = -1.5, 0.0  # swung toward the image's left edge
        line = affine_centerline(self.q[30], S, 0.22, self.angle[30])
        tangent = line[100] - line[99]
        normal = np.array([-tangent[1], tangent[0]]) / np.linalg.norm(tangent)
        u, v = self.cal.lab_to_px(line[100] + 0.008 * normal)  # on the body's edge
        bubbles = {30: (Bubble(u, v, 14.0),), 60: (Bubble(1000.0, 500.0, 16.0),)}
        self.frames = render_affine_frames(self.q, self.angle, self.cal, bubbles=bubbles, seed=3)
        away = replace(self.cal, root_px=(-3000.0, -3000.0))
        self.frames[100] = render_frame(affine_centerline(self.q[100], S, 0.22), away)
        # A glare stripe across the body at 60 % of its length.
        line = affine_centerline(self.q[110], S, 0.22, self.angle[110])
        p0, p1 = self.cal.lab_to_px(line[120] + [[-0.02, 0.0], [0.02, 0.0]]).round().astype(int)
        cv2.line(self.frames[110], tuple(p0), tuple(p1), (200, 200, 200), 8)
        # A specular streak along one edge over the middle half: the silhouette loses ~9 %
        # of its area but no length.
        line = affine_centerline(self.q[115], S, 0.22, self.angle[115])
        tangent = np.gradient(line, axis=0)
        tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
        normal = np.column_stack([-tangent[:, 1], tangent[:, 0]])
        half = 0.5 * np.interp(S, [0, 1], [0.024, 0.008])
        edge = self.cal.lab_to_px((line + normal * half[:, None])[40:160])
        streak = [edge.round().astype(np.int32).reshape(-1, 1, 2)]
        cv2.polylines(self.frames[115], streak, False, (205, 205, 205), 7)
        self.recording = SensorRecording(
            t_s=self.td,
            pressure_kpa=np.column_stack([101 + self.servo, 102 - self.servo, 103 + 0 * self.td]),
            measured_angle_rad=self.servo,
            sample_rate_hz=1000.0,
            length_m=0.22,
        )


@pytest.fixture(scope="module")
def scene() -> Scene:
    return Scene()


@pytest.fixture(scope="module")
def run(scene: Scene):
    return label_recording(scene.frames, scene.cal, scene.recording, FPS, material="dragonskin")


def test_broken_frames_are_flagged_with_their_reason_and_only_they(run) -> None:
    flagged = {
        int(i): r for i, r in zip(run.labels.frame_index, run.labels.reasons, strict=True) if r
    }
    assert flagged == BROKEN
    summary = run.labels.summary()
    assert summary["flagged"] == len(BROKEN)
    assert summary["flagged_frames"][TOUCHES_EDGE] == [90]
    assert np.all(np.isnan(run.labels.q[list(BROKEN)]))


def test_q_recovered_with_the_servo_root_angle(run, scene: Scene) -> None:
    valid = run.labels.valid
    err = np.abs(run.labels.q[valid] - scene.q[valid])
    assert err[:, 0].max() <= 0.03
    assert err[:, 1].max() <= 0.12
    # The frame with a bubble away from the body is labelled as well as the others.
    assert valid[60]
    assert np.all(np.abs(run.labels.q[60] - scene.q[60]) <= [0.03, 0.12])


def test_q_recovered_from_the_video_alone(run, scene: Scene) -> None:
    labels = fit(run.extraction, 0.22, FPS)
    valid = labels.valid
    err = np.abs(labels.q[valid] - scene.q[valid])
    assert err[:, 0].max() <= 0.12
    assert err[:, 1].max() <= 0.25
    tilt = np.abs(labels.video_base_angle_rad[valid] - scene.angle[valid])
    assert tilt.max() <= 0.03


def test_polynomial_labels_describe_the_true_shape(run, scene: Scene) -> None:
    # The cubic is a different model: judge it by where it puts the body, against the truth.
    from estimators.shape import polynomial_centerline

    valid = run.labels.valid
    s = np.linspace(0, 1, 30)
    truth = affine_centerline(scene.q[valid], s, 0.22)
    cubic = polynomial_centerline(run.labels.poly_c[valid], s, 0.22)
    assert np.max(np.linalg.norm(cubic - truth, axis=-1)) < 0.01  # within a centimetre


def test_clock_offset_recovered_within_a_small_fraction_of_a_frame(run) -> None:
    assert run.sync.method == "angle-xcorr"
    assert abs(run.sync.offset_s - OFFSET_S) < 0.05 / FPS
    assert run.sync.angle_bias_rad == pytest.approx(CAMERA_TILT, abs=5e-3)


def test_dataset_puts_labels_on_the_device_clock(run, scene: Scene, tmp_path) -> None:
    ds = load_dataset(save_dataset(run.dataset, tmp_path / "labels.npz"))
    np.testing.assert_allclose(ds.label_t_s, np.arange(N_FRAMES) / FPS + run.sync.offset_s)
    np.testing.assert_array_equal(ds.pressure_kpa, scene.recording.pressure_kpa)
    np.testing.assert_array_equal(ds.sensor_t_s, scene.td)
    assert [int(i) for i in np.flatnonzero(~ds.label_valid)] == sorted(BROKEN)
    assert ds.material == "dragonskin" and ds.camera_fps == FPS
    assert ds.provenance["sync"]["method"] == "angle-xcorr"


def test_frames_outside_the_recording_are_dropped(scene: Scene) -> None:
    # A recording that starts 1 s into the wave covers only the frames after t_dev = 1 s.
    keep = scene.td >= 1.0
    short = replace(
        scene.recording,
        t_s=scene.td[keep],
        pressure_kpa=scene.recording.pressure_kpa[keep],
        measured_angle_rad=scene.servo[keep],
    )
    first = int(np.ceil((1.0 - OFFSET_S) * FPS))
    out = label_recording(scene.frames, scene.cal, short, FPS, sync_event=(0, OFFSET_S))
    assert out.dataset.label_t_s[0] == pytest.approx(first / FPS + OFFSET_S)
    assert out.dataset.label_t_s.size == N_FRAMES - first


@pytest.mark.slow
def test_label_command_end_to_end(scene: Scene, tmp_path) -> None:
    from typer.testing import CliRunner

    from estimators.video.overlay import write_video
    from orchestrator.cli import app

    # A Motion-JPEG video file, as a lab camera might write (JPEG at OpenCV's default
    # quality 95 moves edges by well under a pixel).
    video = write_video(scene.frames, tmp_path / "take.avi", FPS)
    cal = tmp_path / "camera.yaml"
    cal.write_text("root_px: [420, 80]\nmm_per_px: 0.5\nfps: 60\n")
    rec = save_sensor_recording(scene.recording, tmp_path / "rec.npz")
    out = tmp_path / "labels.npz"
    runner = CliRunner()
    args = ["label", str(video), "--calibration", str(cal), "--recording", str(rec)]
    res = runner.invoke(app, [*args, "--out", str(out), "--json"])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["by_reason"] == {
        "area_jump": 1,
        "blob_merged": 1,
        "length_mismatch": 1,
        "no_tentacle": 1,
        "touches_edge": 1,
    }
    assert abs(summary["sync"]["offset_s"] - OFFSET_S) < 0.05 / FPS
    assert load_dataset(out).label_valid.sum() == N_FRAMES - len(BROKEN)

    strip = tmp_path / "preview.png"
    res = runner.invoke(
        app,
        [
            "label",
            str(video),
            "--calibration",
            str(cal),
            "--preview",
            "4",
            "--overlay",
            str(strip),
        ],
    )
    assert res.exit_code == 0, res.output
    image = cv2.imread(str(strip))
    assert image is not None and image.shape[1] == 4 * 480


def test_label_command_bad_input_exits_2_naming_the_problem(tmp_path) -> None:
    from tests.testing.cli import run_tentacle

    cal = tmp_path / "camera.yaml"
    cal.write_text("root_px: [420, 80]\nmm_per_px: -0.5\n")
    folder = tmp_path / "frames"
    folder.mkdir()
    cv2.imwrite(str(folder / "a.png"), np.full((72, 128), 200, np.uint8))
    args = ("label", str(folder), "--calibration", str(cal), "--preview", "1")
    res = run_tentacle(*args, timeout=60)
    assert res.returncode == 2
    assert "mm_per_px" in res.stderr and "Traceback" not in res.stderr


def test_a_subsample_of_refined_angles_still_pins_the_clock(run, scene: Scene) -> None:
    from estimators.video.assemble import sync_angles
    from estimators.video.sync import offset_from_angles

    angle = sync_angles(run.extraction, 0.22, max_frames=40)
    finite = np.isfinite(angle)
    assert 20 <= finite.sum() <= 40
    assert not np.any(finite & ~run.extraction.valid)
    t_cam = np.arange(N_FRAMES) / FPS
    result = offset_from_angles(t_cam, angle, scene.td, scene.servo)
    assert abs(result.offset_s - OFFSET_S) < 0.1 / FPS
