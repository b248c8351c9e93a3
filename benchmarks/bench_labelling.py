"""Video labelling speed at 1280x720 (goal: >= 60 frames/s, faster than the camera).

Frames are rendered once (estimators.video.render: blur, noise, uneven lighting, bubbles)
and held in memory; the timed parts are the per-frame image pass (segmentation and
boundary split), the batched work after it (centerlines, consistency flags, the root-angle
refinement and the affine and cubic fits), and the whole labelling, at two processing
scales. Decoding a Motion-JPEG file is timed separately: it depends on the codec, not on us.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks._table import best_of, print_table

N_FRAMES = 120
BATCH_REPEAT = 10  # the batched stage is timed on 1200 frames (20 s of video)
GOAL_FPS = 60.0


def _frames() -> tuple[list[np.ndarray], object]:
    from estimators.video.calibration import calibration_from_dict
    from estimators.video.render import Bubble, render_affine_frames

    cal = calibration_from_dict({"root_px": [640, 80], "mm_per_px": 0.5, "fps": 60})
    t = np.arange(N_FRAMES) / 60.0
    w = 2 * np.pi * 1.5
    q = np.column_stack([0.9 * np.sin(w * t - 1.0), -1.4 * np.sin(w * t - 2.0)])
    angle = 0.35 * np.sin(w * t)
    bubbles = {i: (Bubble(1000.0, 200.0 + 3 * i, 12.0),) for i in range(0, N_FRAMES, 7)}
    return render_affine_frames(q, angle, cal, bubbles=bubbles, seed=1), cal


def main() -> None:
    import cv2

    from estimators.video.assemble import sync_angles
    from estimators.video.frames import open_frames
    from estimators.video.overlay import write_video
    from estimators.video.pipeline import LabelOptions, extraction_from_outlines, fit
    from estimators.video.segmentation import SegmentationOptions, Segmenter

    frames, cal = _frames()
    rows = []
    for downscale in (2, 1):
        opt = LabelOptions(segmentation=SegmentationOptions(downscale=downscale))
        seg = Segmenter(cal, opt.segmentation)  # type: ignore[arg-type]
        outlines = [seg.outline(f) for f in frames]
        t_image = best_of(lambda seg=seg: [seg.outline(f) for f in frames], repeat=3)

        # The batched stage runs once per video; time it at a realistic video length by
        # repeating the outlines (each frame is fitted independently of the others).
        many = outlines * BATCH_REPEAT
        n_many = len(many)

        def with_recording(many=many, opt=opt) -> None:
            ext = extraction_from_outlines(many, cal, opt)  # type: ignore[arg-type]
            angle = sync_angles(ext, 0.22, opt.sync_frames)  # for the clock sync
            fit(ext, 0.22, 60.0, opt, base_angle_rad=np.nan_to_num(angle))  # servo's angle

        def video_only(many=many, opt=opt) -> None:
            ext = extraction_from_outlines(many, cal, opt)  # type: ignore[arg-type]
            fit(ext, 0.22, 60.0, opt)  # root angle refined on every frame: 4 batched fits

        t_rec = best_of(with_recording, repeat=2) * N_FRAMES / n_many
        t_vid = best_of(video_only, repeat=2) * N_FRAMES / n_many
        stages = (
            ("image pass (per frame)", t_image),
            ("batched: with recording", t_rec),
            ("batched: video only", t_vid),
            ("total, with recording", t_image + t_rec),
            ("total, video only", t_image + t_vid),
        )
        if downscale == 2:
            default_total = t_image + t_rec
        for name, t in stages:
            fps = N_FRAMES / t
            is_total = name.startswith("total")
            rows.append(
                [
                    f"1/{downscale}",
                    name,
                    1e3 * t / N_FRAMES,
                    fps,
                    GOAL_FPS if is_total else "",
                    ("yes" if fps >= GOAL_FPS else "NO") if is_total else "",
                ]
            )
    with tempfile.TemporaryDirectory() as tmp:
        path = write_video(frames, Path(tmp) / "take.avi", 60.0)
        source = open_frames(path)
        t0 = time.perf_counter()
        n = sum(1 for _ in source.frames())
        t_decode = time.perf_counter() - t0
    rows.append(["-", "decode MJPG (not ours)", 1e3 * t_decode / n, n / t_decode, "", ""])
    # From a file: decoding plus the default (1/2) labelling with a recording.
    t_file = t_decode / n + default_total / N_FRAMES
    rows.append(
        [
            "1/2",
            "total incl. decoding",
            1e3 * t_file,
            1 / t_file,
            GOAL_FPS,
            "yes" if 1 / t_file >= GOAL_FPS else "NO",
        ]
    )
    print_table(
        f"Video labelling, {N_FRAMES} frames 1280x720, OpenCV threads {cv2.getNumThreads()} "
        "(best of 3)",
        ["scale", "stage", "ms/frame", "frames/s", "goal fps", "met"],
        rows,
    )


if __name__ == "__main__":
    main()
