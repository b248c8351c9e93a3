"""Video labelling, the parts with closed-form answers: calibration, geometry, clock sync."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.waveform import triangle
from estimators.video import centerline as cl
from estimators.video.calibration import calibration_from_dict, load_calibration
from estimators.video.sensors import SensorRecording, load_sensor_recording, save_sensor_recording
from estimators.video.sync import offset_from_angles, offset_from_event


def test_scale_from_two_marked_points_is_distance_over_pixels() -> None:
    # A 3-4-5 triangle: the points are 500 px apart, 250 mm -> 0.5 mm/px.
    cal = calibration_from_dict(
        {"root_px": [640, 60], "scale": {"points_px": [[100, 100], [400, 500]], "distance_mm": 250}}
    )
    assert cal.m_per_px == pytest.approx(0.5e-3, rel=1e-12)


def test_hanging_down_maps_image_down_to_lab_plus_y_and_image_left_to_plus_x() -> None:
    cal = calibration_from_dict({"root_px": [640, 60], "mm_per_px": 0.5})
    # 200 px below the root is 0.1 m along +y; 40 px to the left is +0.02 m in x.
    np.testing.assert_allclose(cal.px_to_lab([[640, 260], [600, 60]]), [[0, 0.1], [0.02, 0]])
    mirrored = calibration_from_dict({"root_px": [640, 60], "mm_per_px": 0.5, "mirror": True})
    np.testing.assert_allclose(mirrored.px_to_lab([[600, 60]]), [[-0.02, 0]])
    sideways = calibration_from_dict({"root_px": [0, 0], "mm_per_px": 1.0, "hangs": "right"})
    np.testing.assert_allclose(sideways.px_to_lab([[10, 0]]), [[0, 0.01]], atol=1e-15)
    pts = np.array([[3.0, 4.0], [-7.5, 12.25]])
    np.testing.assert_allclose(cal.lab_to_px(cal.px_to_lab(pts)), pts)


@pytest.mark.parametrize(
    ("data", "field"),
    [
        ({"mm_per_px": 0.5}, "root_px"),
        ({"root_px": [1, 2], "mm_per_px": -0.5}, "mm_per_px"),
        ({"root_px": [1, 2]}, "mm_per_px"),
        ({"root_px": [1, 2], "mm_per_px": 0.5, "hangs": "sideways"}, "hangs"),
        ({"root_px": [1, 2], "mm_per_px": 0.5, "threshold": 300}, "threshold"),
        ({"root_px": [1, 2], "mm_per_px": 0.5, "colour": "red"}, "colour"),
    ],
)
def test_bad_calibration_names_the_field(tmp_path, data: dict, field: str) -> None:
    import yaml

    path = tmp_path / "cal.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ValueError, match=field) as info:
        load_calibration(path)
    assert str(path) in str(info.value)


def test_resample_arclength_spaces_points_equally_on_a_circle() -> None:
    # Unevenly sampled quarter circles of radii 1 and 2; equal arc spacing means equal chords
    # of 2 R sin(dphi / 2).
    phi = (np.linspace(0, 1, 40) ** 2) * np.pi / 2
    arcs = np.stack([r * np.column_stack([1 - np.cos(phi), np.sin(phi)]) for r in (1.0, 2.0)])
    out = cl.resample_arclength(arcs, 11)
    chords = np.linalg.norm(np.diff(out, axis=1), axis=-1)
    dphi = (np.pi / 2) / 10
    # The input is a polyline: its chords are within 1e-3 of the circle's.
    np.testing.assert_allclose(chords[0], 2 * math.sin(dphi / 2), rtol=2e-3)
    np.testing.assert_allclose(chords[1], 4 * math.sin(dphi / 2), rtol=2e-3)
    np.testing.assert_allclose(out[:, 0], 0, atol=1e-15)
    np.testing.assert_allclose(out[:, -1], arcs[:, -1])


def test_base_angle_of_a_straight_line_and_of_a_circular_arc() -> None:
    s = np.linspace(0, 1, 50)
    theta = np.array([0.3, -0.7])
    lines = np.stack([np.column_stack([-np.sin(t) * s, np.cos(t) * s]) for t in theta])
    np.testing.assert_allclose(cl.base_angle(lines), theta, atol=1e-12)
    # Arc of constant curvature k leaving the origin at angle a0: alpha(s) = a0 + k s.
    a0, k = 0.2, 2.0
    alpha = a0 + k * s
    arc = np.column_stack([-(np.cos(a0) - np.cos(alpha)) / k, (np.sin(alpha) - np.sin(a0)) / k])
    # The quadratic fit leaves an error of order k^3 h^2 over the window h = 0.15.
    assert cl.base_angle(arc[None])[0] == pytest.approx(a0, abs=5e-3)


def test_root_frame_undoes_the_base_rotation() -> None:
    s = np.linspace(0, 1, 20)
    line = np.column_stack([-np.sin(0.4) * s, np.cos(0.4) * s])[None]
    np.testing.assert_allclose(
        cl.to_root_frame(line, [0.4])[0], np.column_stack([0 * s, s]), atol=1e-15
    )


def _randomised_triangle(t: np.ndarray, f_hz: float, seed: int) -> np.ndarray:
    """A triangle wave whose amplitude changes every cycle (the paper's training motion)."""
    rng = np.random.default_rng(seed)
    amp = rng.uniform(0.1, 0.5, int(t[-1] * f_hz) + 2)
    return amp[np.floor(t * f_hz).astype(int)] * triangle(f_hz * t)


def test_sync_recovers_a_known_offset_to_a_small_fraction_of_a_frame() -> None:
    fps, offset = 60.0, 0.137
    td = np.arange(0.0, 30.0, 1e-3)
    da = _randomised_triangle(td, 1.3, seed=4)
    tc = np.arange(int(25 * fps)) / fps
    rng = np.random.default_rng(5)
    # What the video sees: the servo angle at device time t_cam + offset, a mounting bias,
    # measurement noise of 5 mrad, and some flagged frames.
    va = np.interp(tc + offset, td, da) + 0.03 + rng.normal(0, 0.005, tc.size)
    va[rng.random(tc.size) < 0.1] = np.nan
    result = offset_from_angles(tc, va, td, da)
    assert abs(result.offset_s - offset) < 0.05 / fps
    assert result.angle_bias_rad == pytest.approx(0.03, abs=2e-3)
    assert result.correlation > 0.99


def test_sync_of_a_negative_offset_camera_started_late() -> None:
    fps, offset = 30.0, -1.234
    td = np.arange(0.0, 20.0, 2e-3)
    da = _randomised_triangle(td, 0.9, seed=8)
    tc = np.arange(int(15 * fps)) / fps
    va = np.interp(tc + offset, td, da)
    assert abs(offset_from_angles(tc, va, td, da).offset_s - offset) < 0.01 / fps


def test_sync_event_is_device_time_minus_frame_time() -> None:
    assert offset_from_event(120, 60.0, 2.137).offset_s == pytest.approx(0.137)
    with pytest.raises(ValueError, match="fps"):
        offset_from_event(1, 0.0, 1.0)


def test_sensor_recording_round_trip_and_bad_files(tmp_path) -> None:
    t = np.arange(0, 1, 1e-3)
    rec = SensorRecording(
        t_s=t,
        pressure_kpa=np.column_stack([101 + t, 102 + t, 103 + t]),
        measured_angle_rad=np.sin(t),
        sample_rate_hz=1000.0,
        length_m=0.22,
    )
    path = save_sensor_recording(rec, tmp_path / "rec.npz", material="dragonskin")
    back = load_sensor_recording(path)
    np.testing.assert_array_equal(back.pressure_kpa, rec.pressure_kpa)
    assert back.material == "dragonskin" and back.length_m == 0.22
    np.savez(tmp_path / "bad.npz", t_s=t)
    with pytest.raises(ValueError, match="pressure_kpa"):
        load_sensor_recording(tmp_path / "bad.npz")
    with pytest.raises(ValueError, match="strictly increasing"):
        SensorRecording(t[::-1].copy(), rec.pressure_kpa, rec.measured_angle_rad, 1000.0)


def _one_frame(cal, q=(0.8, -1.0), angle=0.2, **options):
    from estimators.shape import affine_centerline
    from estimators.video.render import RenderOptions, render_frame

    truth = affine_centerline(np.array(q), np.linspace(0, 1, 200), cal.length_m, angle)
    return render_frame(truth, cal, RenderOptions(**options), np.random.default_rng(2)), truth


def _centerline_error_m(cal, frame, truth) -> float:
    """Largest distance from the measured centerline's points to the true curve."""
    from estimators.video.segmentation import SegmentationOptions, Segmenter

    outline = Segmenter(cal, SegmentationOptions()).outline(frame)
    assert outline.ok, outline.reason
    measured = cal.px_to_lab(outline.centerline_px)
    dense = np.array(
        [np.interp(np.linspace(0, 1, 4000), np.linspace(0, 1, 200), c) for c in truth.T]
    ).T
    d = np.linalg.norm(measured[:, None, :] - dense[None, :, :], axis=-1).min(axis=1)
    return float(d[measured[:, 1] > 0.02].max())  # beyond the root's cut face


def test_centerline_lies_on_the_true_curve_with_roi_background_and_either_polarity() -> None:
    from dataclasses import replace

    from estimators.video.render import render_frame

    cal = calibration_from_dict({"root_px": [640, 80], "mm_per_px": 0.5})
    frame, truth = _one_frame(cal)
    assert _centerline_error_m(cal, frame, truth) < 1e-3
    # Only a region of interest is processed: same answer.
    roi = replace(cal, roi_px=(300, 40, 700, 560))
    assert _centerline_error_m(roi, frame, truth) < 1e-3
    # With an image of the empty tank (fresh noise) the background is subtracted instead.
    far = replace(cal, root_px=(-5000.0, -5000.0))
    empty = render_frame(truth, far, rng=np.random.default_rng(9))
    with_bg = replace(cal, background=empty[..., 0].copy())
    assert _centerline_error_m(with_bg, frame, truth) < 1e-3
    # A light body on dark water.
    light = replace(cal, polarity="light")
    assert _centerline_error_m(light, 255 - frame, truth) < 1e-3
    # A fixed threshold between the body's and the water's contrast works too.
    fixed = replace(cal, threshold=60)
    assert _centerline_error_m(fixed, frame, truth) < 1e-3


def test_a_threshold_above_the_body_contrast_finds_no_tentacle() -> None:
    from dataclasses import replace

    from estimators.video.segmentation import NO_TENTACLE, SegmentationOptions, Segmenter

    cal = calibration_from_dict({"root_px": [640, 80], "mm_per_px": 0.5})
    frame, _ = _one_frame(cal)
    outline = Segmenter(replace(cal, threshold=250), SegmentationOptions()).outline(frame)
    assert outline.reason == NO_TENTACLE


def test_split_contour_of_a_straight_rounded_body_gives_its_axis() -> None:
    from estimators.video.segmentation import split_contour

    # A 20-wide body hanging 200 from (0, 0) with a round end of radius 10 (a stadium),
    # traced with unit steps like OpenCV's contours, root at the middle of its top edge.
    phi = np.linspace(np.pi, 0.0, 33)[1:-1]  # steps of ~1, one point at the very end
    cap = [(-10 * np.cos(p), 190 + 10 * np.sin(p)) for p in phi]
    contour = np.array(
        [(x, 0) for x in range(0, -10, -1)]
        + [(-10, y) for y in range(0, 191)]
        + cap
        + [(10, y) for y in range(190, 0, -1)]
        + [(x, 0) for x in range(10, 0, -1)],
        dtype=float,
    )
    sides = split_contour(contour, np.array([0.0, 0.0]), 64)
    assert sides is not None
    a, b = sides
    mean = 0.5 * (a + b)
    np.testing.assert_allclose(mean[:, 0], 0.0, atol=0.5)  # the axis, to half a unit
    np.testing.assert_allclose(mean[-1], [0.0, 200.0], atol=0.5)  # the tip, on the axis
    assert {round(a[32, 0]), round(b[32, 0])} == {-10, 10}  # the two long sides


def test_split_contour_refuses_a_blob_merged_at_the_root_longer_than_the_body() -> None:
    from estimators.video.segmentation import split_contour

    # A body 20 x 200 with a 300-long spur (a chain of bubbles, a cable) joined at the root:
    # the farthest point is the spur's end, and one "side" is the whole body's outline.
    pts = [(0, 0), (-300, 0), (-300, 10), (-10, 10), (-10, 200), (10, 200), (10, 0)]
    dense = []
    for p, q in zip(pts, pts[1:] + pts[:1], strict=True):
        n = int(max(abs(q[0] - p[0]), abs(q[1] - p[1])))
        dense += [(p[0] + (q[0] - p[0]) * k / n, p[1] + (q[1] - p[1]) * k / n) for k in range(n)]
    assert split_contour(np.array(dense, dtype=float), np.array([0.0, 0.0]), 64) is None


def test_image_folder_frames_come_in_name_order(tmp_path) -> None:
    import cv2

    from estimators.video.frames import open_frames

    for name, level in (("b.png", 20), ("a.png", 10), ("c.png", 30)):
        cv2.imwrite(str(tmp_path / name), np.full((8, 12), level, np.uint8))
    (tmp_path / "notes.txt").write_text("not a frame")
    source = open_frames(tmp_path)
    assert (source.count, source.fps, source.width_px, source.height_px) == (3, None, 12, 8)
    assert [int(f[0, 0]) for f in source.frames()] == [10, 20, 30]
    with pytest.raises(ValueError, match="no such"):
        open_frames(tmp_path / "missing.mp4")


def test_a_root_or_roi_outside_the_frame_is_an_error_not_a_video_of_empty_frames() -> None:
    from dataclasses import replace

    from estimators.video.segmentation import SegmentationOptions, Segmenter

    frame = np.full((720, 1280), 200, np.uint8)
    cal = calibration_from_dict({"root_px": [1400, 80], "mm_per_px": 0.5})
    with pytest.raises(ValueError, match="root_px"):
        Segmenter(cal, SegmentationOptions()).outline(frame)
    roi = replace(cal, root_px=(640.0, 80.0), roi_px=(1000, 0, 400, 300))
    with pytest.raises(ValueError, match="roi_px"):
        Segmenter(roi, SegmentationOptions()).outline(frame)


def test_a_shape_the_affine_model_cannot_describe_is_flagged_not_labelled() -> None:
    from scipy.integrate import cumulative_trapezoid

    from estimators.video.pipeline import FIT_POOR, extract, fit
    from estimators.video.render import render_affine_frames, render_frame

    cal = calibration_from_dict({"root_px": [640, 80], "mm_per_px": 0.5})
    q = np.array([[0.5, -0.5], [0.6, -0.4], [0.7, -0.3], [0.8, -0.2], [0.9, -0.1]])
    frames = render_affine_frames(q, np.zeros(5), cal)
    # A full wave of bending (alpha = 0.6 sin(2 pi s)): an S, which no affine curvature makes.
    s = np.linspace(0, 1, 400)
    alpha = 0.6 * np.sin(2 * np.pi * s)
    s_curve = 0.22 * np.column_stack(
        [
            -cumulative_trapezoid(np.sin(alpha), s, initial=0),
            cumulative_trapezoid(np.cos(alpha), s, initial=0),
        ]
    )
    frames[2] = render_frame(s_curve, cal)
    labels = fit(extract(frames, cal), 0.22, 60.0)
    assert labels.reasons == ("", "", FIT_POOR, "", "")
    assert np.all(np.isnan(labels.q[2])) and np.all(np.isnan(labels.poly_c[2]))
    np.testing.assert_allclose(labels.q[[0, 1, 3, 4]], q[[0, 1, 3, 4]], atol=0.1)


@pytest.mark.parametrize(
    ("hangs", "mirror", "root"),
    [("up", False, [640, 640]), ("left", False, [1200, 360]), ("right", True, [80, 360])],
)
def test_any_hanging_direction_and_mirror_recovers_q(hangs: str, mirror: bool, root) -> None:
    from estimators.video.pipeline import extract, fit
    from estimators.video.render import render_affine_frames

    cal = calibration_from_dict(
        {"root_px": root, "mm_per_px": 0.5, "hangs": hangs, "mirror": mirror}
    )
    q = np.array([[1.0, -1.2], [-0.6, 1.5], [0.3, 0.4], [-1.2, -0.5]])
    angle = np.array([0.2, -0.3, 0.1, 0.0])
    labels = fit(extract(render_affine_frames(q, angle, cal, seed=4), cal), 0.22, 60.0)
    assert all(not r for r in labels.reasons)
    # From the video alone (no servo angle): the documented video-only accuracy.
    err = np.abs(labels.q - q)
    assert err[:, 0].max() <= 0.12 and err[:, 1].max() <= 0.25, err
    np.testing.assert_allclose(labels.base_angle_rad, angle, atol=0.03)
