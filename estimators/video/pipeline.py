"""Frames to shape labels: segment every frame, flag the failures, fit both shape models.

Three steps, so that the slow part is batched and the checks can see neighbouring frames:

1. ``extract``: per frame, the outline (estimators.video.segmentation), its mean centerline
   in lab-frame metres resampled by arc length from the root, its length, silhouette area,
   width profile and the root segment's lab angle. Per-frame failures are flagged here.
2. consistency flags that need the other frames: the silhouette's area against the running
   median of its neighbours (a planar body's silhouette keeps its area as it bends, so a
   jump means a bubble or shadow merged, or a piece lost) and its width profile against
   the video's median profile (a merged bubble bulges one side).
3. ``fit``: the valid centerlines are rotated into the root frame (by the base angle from
   the video, or the servo's after synchronisation) and fitted in one batch with
   ``estimators.shape.fit_affine`` (batched Levenberg-Marquardt; frames that end badly are
   re-solved from their neighbour's solution: the warm start) and ``fit_polynomial``.
   A fit whose centerline stays far from the measured one is flagged too.

Flagged frames keep NaN labels and their reason; nothing is fitted to garbage.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from estimators import shape
from estimators.video import centerline as cl
from estimators.video.calibration import CameraCalibration
from estimators.video.segmentation import Outline, SegmentationOptions, Segmenter

LENGTH_MISMATCH = "length_mismatch"  # centerline far from the body's length: outline broken
AREA_JUMP = "area_jump"  # silhouette area far from its neighbours': something merged or lost
BLOB_MERGED = "blob_merged"  # width profile bulges: a bubble or other blob merged on a side
FIT_POOR = "fit_poor"  # the affine model stays far from the measured centerline
NO_BASE_ANGLE = "no_base_angle"  # no servo angle for this frame (outside the recording)


@dataclass(frozen=True)
class LabelOptions:
    segmentation: SegmentationOptions = field(default_factory=SegmentationOptions)
    n_points: int = 50  # centerline points from root to tip handed to the fits
    length_tolerance: float = 0.10  # |centerline length / L - 1| above this is flagged
    area_tolerance: float = 0.06  # |area / neighbours' median - 1| above this is flagged
    area_window: int = 61  # frames in the running median of the area
    width_tolerance_m: float = 0.004  # largest allowed excess over the median width profile
    fit_tolerance_m: float = 0.005  # RMS distance of the affine fit from the centerline
    root_fraction: float = 0.15  # share of the body used to measure the root's angle
    root_skip_fraction: float = 0.6  # x max_width_m: the mean is not trusted that near the root
    sync_frames: int = 600  # frames whose root angle is refined for the clock sync (at most)

    def __post_init__(self) -> None:
        if self.n_points < 4:
            raise ValueError(f"n_points must be >= 4, got {self.n_points!r}")
        for name in (
            "length_tolerance",
            "area_tolerance",
            "width_tolerance_m",
            "fit_tolerance_m",
            "root_fraction",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if self.area_window < 1:
            raise ValueError(f"area_window must be >= 1, got {self.area_window!r}")


@dataclass(frozen=True)
class Extraction:
    """What the image pass measured, per frame (NaN where the frame failed)."""

    frame_index: NDArray[np.int64]  # (m,)
    centerline_lab: NDArray[np.float64]  # (m, n_points, 2) m, lab frame, from the root
    length_m: NDArray[np.float64]  # (m,)
    area_m2: NDArray[np.float64]  # (m,)
    width_m: NDArray[np.float64]  # (m, 2 n_boundary) nearest distance across, per side
    video_base_angle_rad: NDArray[np.float64]  # (m,) lab angle of the root segment
    reasons: tuple[str, ...]  # (m,) "" for a usable frame

    @property
    def valid(self) -> NDArray[np.bool_]:
        return np.array([not r for r in self.reasons], dtype=bool)


@dataclass(frozen=True)
class Labels:
    """Shape labels of a video: one row per frame, on the camera clock."""

    frame_index: NDArray[np.int64]  # (m,)
    t_cam_s: NDArray[np.float64]  # (m,) frame_index / fps
    q: NDArray[np.float64]  # (m, 2) affine q1, q2 (rad), root frame; NaN where flagged
    poly_c: NDArray[np.float64]  # (m, 3) cubic c1, c2, c3, root frame; NaN where flagged
    base_angle_rad: NDArray[np.float64]  # (m,) the lab angle used to reach the root frame
    video_base_angle_rad: NDArray[np.float64]  # (m,) root segment's lab angle in the video
    centerline_lab: NDArray[np.float64]  # (m, n, 2)
    reasons: tuple[str, ...]
    length_m: float

    @property
    def valid(self) -> NDArray[np.bool_]:
        return np.array([not r for r in self.reasons], dtype=bool)

    def summary(self) -> dict[str, Any]:
        """Counts by reason and the flagged frame indices (JSON-ready)."""
        return summarise(self.frame_index, self.reasons)


def summarise(frame_index: ArrayLike, reasons: Iterable[str]) -> dict[str, Any]:
    reasons = list(reasons)
    idx = np.asarray(frame_index)
    counts = Counter(r for r in reasons if r)
    return {
        "frames": len(reasons),
        "valid": len(reasons) - sum(counts.values()),
        "flagged": sum(counts.values()),
        "by_reason": dict(sorted(counts.items())),
        "flagged_frames": {
            reason: [int(idx[i]) for i, r in enumerate(reasons) if r == reason]
            for reason in sorted(counts)
        },
    }


def _nearest_width(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """For each point of either side, the distance to the nearest point of the other side.

    Returns (2n,): side a's points first. A bulge on one side shows in that side's half.
    """
    d = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=-1)
    return np.concatenate([d.min(axis=1), d.min(axis=0)])


def extract(
    frames: Iterable[NDArray[np.uint8]],
    calibration: CameraCalibration,
    options: LabelOptions | None = None,
    first_index: int = 0,
) -> Extraction:
    """Segment every frame and flag what can be judged from the frame and its neighbours."""
    opt = options or LabelOptions()
    seg = Segmenter(calibration, opt.segmentation)
    outlines: list[Outline] = [seg.outline(f) for f in frames]
    return extraction_from_outlines(outlines, calibration, opt, first_index)


def extraction_from_outlines(
    outlines: list[Outline],
    calibration: CameraCalibration,
    options: LabelOptions,
    first_index: int = 0,
) -> Extraction:
    """Turn per-frame outlines into lab-frame centerlines and flags (vectorised over frames)."""
    opt = options
    m, n = len(outlines), opt.n_points
    nb = opt.segmentation.n_boundary
    reasons = [o.reason for o in outlines]
    px = calibration.m_per_px
    centre_px = np.stack([o.centerline_px for o in outlines]) if m else np.empty((0, nb, 2))
    area = np.array([o.area_px for o in outlines]) * px * px
    width = np.full((m, 2 * nb), np.nan)
    for i, o in enumerate(outlines):
        if o.ok:
            width[i] = _nearest_width(o.side_a_px, o.side_b_px) * px
    centerline = np.full((m, n, 2), np.nan)
    length = np.full(m, np.nan)
    angle = np.full(m, np.nan)
    ok = np.flatnonzero([not r for r in reasons])
    if ok.size:
        skip = opt.root_skip_fraction * opt.segmentation.max_width_m
        lab = cl.advancing_from_root(calibration.px_to_lab(centre_px[ok]), skip)
        length[ok] = cl.polyline_length(lab)
        centerline[ok] = cl.resample_arclength(lab, n)
        angle[ok] = cl.base_angle(centerline[ok], opt.root_fraction)
    rel = np.abs(length / calibration.length_m - 1.0)
    for j in ok:
        if rel[j] > opt.length_tolerance:
            reasons[j] = LENGTH_MISMATCH
    reasons = _consistency_flags(reasons, area, width, opt)
    return Extraction(
        frame_index=np.arange(first_index, first_index + m, dtype=np.int64),
        centerline_lab=centerline,
        length_m=length,
        area_m2=area,
        width_m=width,
        video_base_angle_rad=angle,
        reasons=tuple(reasons),
    )


def _consistency_flags(
    reasons: list[str],
    area: NDArray[np.float64],
    width: NDArray[np.float64],
    opt: LabelOptions,
) -> list[str]:
    from scipy.ndimage import median_filter

    reasons = list(reasons)
    ok = np.array([not r for r in reasons])
    if ok.sum() < 3:
        return reasons  # too few frames to say what normal looks like
    idx = np.arange(len(reasons))
    filled = np.interp(idx, idx[ok], area[ok])
    window = min(opt.area_window, len(reasons)) | 1
    neighbours = median_filter(filled, size=window, mode="nearest")
    jump = np.abs(area / neighbours - 1.0) > opt.area_tolerance
    ref = np.median(width[ok], axis=0)
    excess = np.max(width - ref, axis=1)
    for i in np.flatnonzero(ok):
        if excess[i] > opt.width_tolerance_m:
            reasons[i] = BLOB_MERGED
        elif jump[i]:
            reasons[i] = AREA_JUMP
    return reasons


def _root_frame_cost(
    centerline_lab: NDArray[np.float64],
    angle: NDArray[np.float64],
    length_m: float,
    q0: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Affine fit in the root frame reached by ``angle``: q (t, 2) and RMS misfit (t,) in m.

    The misfit compares the model and the measured centerline at equal arc length, the
    measured one rescaled to the model's length (the fit's own scale is free).
    """
    root = cl.to_root_frame(centerline_lab, angle)
    q = shape.fit_affine(root, length_m, q0=q0)
    n = centerline_lab.shape[1]
    model = shape.affine_centerline(q, np.linspace(0.0, 1.0, n), length_m)
    scale = length_m / cl.polyline_length(root)
    rms = np.sqrt(np.mean(np.sum((model - root * scale[:, None, None]) ** 2, -1), -1))
    return q, rms


def refine_base_angle(
    centerline_lab: NDArray[np.float64],
    first_guess_rad: NDArray[np.float64],
    length_m: float,
    step_rad: float = 0.02,
) -> NDArray[np.float64]:
    """The root's lab angle that lets the affine model fit best (variable projection).

    A root-frame fit is ill-conditioned in the base angle: an error d in it is absorbed as
    q1 ~ 3d, q2 ~ -3d. The root segment's angle alone is biased by the outline's root end;
    here the whole body decides: the affine misfit as a function of the angle (q refitted at
    each) is sampled at the first guess and +-step, and a parabola through the three points
    gives the minimum (clipped to +-step). Frames are done together.
    """
    a0 = np.asarray(first_guess_rad, dtype=np.float64)
    q, c0 = _root_frame_cost(centerline_lab, a0, length_m)
    _, cm = _root_frame_cost(centerline_lab, a0 - step_rad, length_m, q0=q)
    _, cp = _root_frame_cost(centerline_lab, a0 + step_rad, length_m, q0=q)
    c0, cm, cp = c0**2, cm**2, cp**2
    curvature = cm - 2.0 * c0 + cp
    safe = np.where(curvature > 0, curvature, 1.0)
    delta = np.where(curvature > 0, 0.5 * step_rad * (cm - cp) / safe, 0.0)
    return a0 + np.clip(delta, -step_rad, step_rad)


def fit(
    extraction: Extraction,
    length_m: float,
    fps: float,
    options: LabelOptions | None = None,
    base_angle_rad: ArrayLike | None = None,
) -> Labels:
    """Fit the affine and cubic models to every valid frame, in the root frame.

    ``base_angle_rad`` (m,) is the lab angle of the root per frame (e.g. the servo's measured
    angle mapped onto the frames by the synchronisation): one batched fit. Without it the
    angle comes from the video: the root segment's angle refined by ``refine_base_angle``
    (three more batched fits). ``Labels.video_base_angle_rad`` is the extraction's angle,
    refined in the second case.
    """
    opt = options or LabelOptions()
    if not fps > 0:
        raise ValueError(f"fps must be > 0, got {fps!r}")
    m = len(extraction.reasons)
    valid = extraction.valid
    video_angle = extraction.video_base_angle_rad.copy()
    if base_angle_rad is None:
        ok = np.flatnonzero(valid)
        if ok.size:
            video_angle[ok] = refine_base_angle(
                extraction.centerline_lab[ok], video_angle[ok], length_m
            )
        angle = video_angle
    else:
        angle = np.asarray(base_angle_rad, dtype=np.float64)
        if angle.shape != (m,):
            raise ValueError(f"base_angle_rad must have shape ({m},), got {angle.shape}")
    reasons = list(extraction.reasons)
    q = np.full((m, 2), np.nan)
    poly = np.full((m, 3), np.nan)
    ok = np.flatnonzero(valid & np.isfinite(angle))
    for i in np.flatnonzero(valid & ~np.isfinite(angle)):
        reasons[i] = NO_BASE_ANGLE
    if ok.size:
        q_ok, rms = _root_frame_cost(extraction.centerline_lab[ok], angle[ok], length_m)
        root = cl.to_root_frame(extraction.centerline_lab[ok], angle[ok])
        q[ok] = q_ok
        poly[ok] = shape.fit_polynomial(root, length_m)
        for j, i in enumerate(ok):
            if rms[j] > opt.fit_tolerance_m:
                reasons[i] = FIT_POOR
                q[i] = np.nan
                poly[i] = np.nan
    return Labels(
        frame_index=extraction.frame_index,
        t_cam_s=extraction.frame_index / float(fps),
        q=q,
        poly_c=poly,
        base_angle_rad=angle,
        video_base_angle_rad=video_angle,
        centerline_lab=extraction.centerline_lab,
        reasons=tuple(reasons),
        length_m=float(length_m),
    )


def label_frames(
    frames: Iterable[NDArray[np.uint8]],
    calibration: CameraCalibration,
    fps: float,
    options: LabelOptions | None = None,
) -> Labels:
    """The whole pipeline without a recording: base angle from the video itself."""
    opt = options or LabelOptions()
    ext = extract(frames, calibration, opt)
    return fit(ext, calibration.length_m, fps, opt)
