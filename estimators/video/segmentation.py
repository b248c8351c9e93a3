"""One frame to the tentacle's outline: contrast, binarise, the blob at the root, two boundaries.

The paper's pipeline (its Fig. 3b): the image is contrasted and binarised, the tentacle's
contour is extracted, and the centerline is the mean of the two boundaries. Here:

1. grayscale, crop to the region of interest, downscale by an integer factor (speed);
2. contrast: subtract the empty-tank background frame if the calibration has one, else
   flatten uneven lighting with a morphological black-hat (top-hat for a light tentacle)
   whose kernel is wider than the tentacle, so only features narrower than it survive;
3. Gaussian blur and Otsu's threshold (or the calibration's fixed threshold);
4. of the blobs' outer contours, the one enclosing most area within reach of the root pixel;
5. its outer contour, split at the root (the contour point nearest the root pixel) and at
   the tip (first the farthest point from the root, then refined to the contour's extreme
   along the tip's own direction), both sides resampled by normalised arc length, and
   averaged.

Every image operation is OpenCV's; only the contour split is numpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from estimators.video.calibration import CameraCalibration
from estimators.video.images import uint8_image

# Reasons a frame is not labelled (the pipeline adds those that need neighbouring frames).
NO_TENTACLE = "no_tentacle"  # nothing at the root: out of view, or the root is hidden
TOUCHES_EDGE = "touches_edge"  # the silhouette reaches the image/ROI edge: partly out of view
SPLIT_FAILED = "split_failed"  # the contour cannot be split into two plausible boundaries


@dataclass(frozen=True)
class SegmentationOptions:
    """Knobs of the per-frame image step (defaults suit 1280x720 at ~0.5 mm/px)."""

    downscale: int = 2  # integer factor applied after the ROI crop
    blur_sigma_px: float = 1.0  # Gaussian blur before thresholding, in work pixels
    max_width_m: float = 0.03  # wider than the tentacle's root: sets the flattening kernel
    n_boundary: int = 64  # points per boundary after resampling
    flatten: bool = True  # black-hat flattening when there is no background frame
    min_contrast: float = 20.0  # gray levels: an Otsu threshold below this is noise
    coarse_lighting: bool = True  # estimate the lighting on a coarser image (faster)

    def __post_init__(self) -> None:
        if self.downscale < 1:
            raise ValueError(f"downscale must be an integer >= 1, got {self.downscale!r}")
        if not self.blur_sigma_px >= 0:
            raise ValueError(f"blur_sigma_px must be >= 0, got {self.blur_sigma_px!r}")
        if not self.max_width_m > 0:
            raise ValueError(f"max_width_m must be > 0, got {self.max_width_m!r}")
        if self.n_boundary < 8:
            raise ValueError(f"n_boundary must be >= 8, got {self.n_boundary!r}")


@dataclass(frozen=True)
class Outline:
    """The outline of one frame in full-resolution pixel coordinates (NaN where it failed)."""

    reason: str  # "" when the outline is usable
    area_px: float  # area inside the outline, in full-resolution pixels
    side_a_px: NDArray[np.float64]  # (n, 2) boundary from root to tip
    side_b_px: NDArray[np.float64]  # (n, 2) the other boundary from root to tip
    threshold: float  # the threshold used on the contrasted image

    @property
    def ok(self) -> bool:
        return not self.reason

    @property
    def centerline_px(self) -> NDArray[np.float64]:
        """The paper's centerline: the mean of the two boundaries."""
        return 0.5 * (self.side_a_px + self.side_b_px)

    @property
    def width_px(self) -> NDArray[np.float64]:
        """Distance between the boundaries at matching normalised arc length."""
        return np.linalg.norm(self.side_a_px - self.side_b_px, axis=-1)


class Segmenter:
    """Per-frame segmentation with the calibration's precomputed crop, kernel and masks."""

    def __init__(self, calibration: CameraCalibration, options: SegmentationOptions) -> None:
        self.cal = calibration
        self.opt = options
        d = options.downscale
        self._roi = calibration.roi_px
        u0, v0 = (self._roi[0], self._roi[1]) if self._roi else (0, 0)
        # Work pixel i covers full pixels d*i .. d*i+d-1 (INTER_AREA): its centre is below.
        self._offset = np.array([u0 + (d - 1) / 2.0, v0 + (d - 1) / 2.0])
        self._root_work = (np.asarray(calibration.root_px) - self._offset) / d
        width_work = options.max_width_m / calibration.m_per_px / d
        k = int(np.ceil(1.5 * width_work)) | 1
        # A square (not a disc): OpenCV erodes with it in separable passes, ~5x faster.
        self._kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (k, k))
        # Lighting is estimated on a coarser image where that kernel is ~11 pixels.
        self._coarse = max(1, k // 11) if options.coarse_lighting else 1
        kc = int(np.ceil(k / self._coarse)) | 1
        self._coarse_kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (kc, kc))
        # The blob must come this close to the root: about a root radius.
        self._root_reach = max(2.0, 0.5 * width_work)
        # A body has at least a tenth of length x width: anything smaller is noise.
        length_work = calibration.length_m / calibration.m_per_px / d
        self._min_area = 0.1 * length_work * width_work
        self._background: NDArray[np.uint8] | None = None
        if calibration.background is not None:
            self._background = self._prepare(calibration.background)

    def _prepare(self, image: NDArray[np.uint8]) -> NDArray[np.uint8]:
        """Grayscale, ROI crop, downscale."""
        gray = image if image.ndim == 2 else uint8_image(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY))
        if self._roi is not None:
            u0, v0, w, h = self._roi
            if u0 < 0 or v0 < 0 or u0 + w > gray.shape[1] or v0 + h > gray.shape[0]:
                raise ValueError(
                    f"roi_px {list(self._roi)} does not fit in a {gray.shape[1]}x"
                    f"{gray.shape[0]} frame"
                )
            gray = gray[v0 : v0 + h, u0 : u0 + w]
        d = self.opt.downscale
        if d > 1:
            h, w = gray.shape
            gray = uint8_image(cv2.resize(gray, (w // d, h // d), interpolation=cv2.INTER_AREA))
        return gray

    def _flatten(self, gray: NDArray[np.uint8]) -> NDArray[np.uint8]:
        """The body's contrast against the lighting: a black-hat (top-hat if light).

        The lighting is estimated by a closing (opening) with a square wider than the body,
        which fills the body in with the light around it. Lighting varies slowly, so the
        estimate is made on an image ``coarse`` times smaller and scaled back up: the same
        black-hat at a fraction of the cost.
        """
        h, w = gray.shape
        c = self._coarse
        dark = self.cal.polarity == "dark"
        if c == 1:
            op = cv2.MORPH_BLACKHAT if dark else cv2.MORPH_TOPHAT
            return uint8_image(cv2.morphologyEx(gray, op, self._kernel))
        small = cv2.resize(gray, (max(1, w // c), max(1, h // c)), interpolation=cv2.INTER_AREA)
        op = cv2.MORPH_CLOSE if dark else cv2.MORPH_OPEN
        light = cv2.resize(
            cv2.morphologyEx(small, op, self._coarse_kernel), (w, h), interpolation=cv2.INTER_LINEAR
        )
        return uint8_image(cv2.subtract(light, gray) if dark else cv2.subtract(gray, light))

    def binarise(self, image: NDArray[np.uint8]) -> tuple[NDArray[np.uint8], float]:
        """Contrast and threshold: a 0/255 mask of tentacle pixels in work coordinates."""
        gray = self._prepare(image)
        if self._background is not None:
            if self._background.shape != gray.shape:
                raise ValueError(
                    f"background frame has shape {self._background.shape} after crop, "
                    f"frame has {gray.shape}"
                )
            contrast = cv2.absdiff(gray, self._background)
        elif self.opt.flatten:
            contrast = self._flatten(gray)
        else:
            contrast = 255 - gray if self.cal.polarity == "dark" else gray
        if self.opt.blur_sigma_px > 0:
            contrast = cv2.GaussianBlur(contrast, (0, 0), self.opt.blur_sigma_px)
        if self.cal.threshold is not None:
            t, mask = cv2.threshold(contrast, self.cal.threshold, 255, cv2.THRESH_BINARY)
        else:
            t, mask = cv2.threshold(contrast, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
            if t < self.opt.min_contrast:
                # Otsu always splits something: on an empty frame it splits the noise.
                t, mask = cv2.threshold(contrast, self.opt.min_contrast, 255, cv2.THRESH_BINARY)
        return uint8_image(mask), float(t)

    def outline(self, image: NDArray[np.uint8]) -> Outline:
        """Segment one frame (BGR or grayscale, full resolution)."""
        n = self.opt.n_boundary
        mask, thr = self.binarise(image)
        nan = np.full((n, 2), np.nan)

        def fail(reason: str, area: float = 0.0) -> Outline:
            return Outline(reason, area, nan, nan, thr)

        h, w = mask.shape
        ru, rv = self._root_work
        if not (0 <= ru < w and 0 <= rv < h):
            raise ValueError(
                f"root_px {list(self.cal.root_px)} lies outside the processed image "
                f"(the frame or roi_px): check the calibration"
            )
        # Outer contours of every blob (holes, e.g. a bubble's bright centre, are ignored);
        # the body is the largest reaching within a root radius of the root.
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        root = (float(ru), float(rv))
        best, best_area = None, 0.0
        for c in contours:
            if len(c) < 8:
                continue
            if cv2.pointPolygonTest(c, root, True) < -self._root_reach:
                continue
            area = cv2.contourArea(c)
            if area > best_area:
                best, best_area = c, area
        d2 = float(self.opt.downscale) ** 2
        if best is None or best_area < self._min_area:
            return fail(NO_TENTACLE, best_area * d2)  # nothing, or a speck of noise
        contour = best.reshape(-1, 2).astype(np.float64)
        if self._touches_edge(contour, w, h):
            return fail(TOUCHES_EDGE, best_area * d2)
        sides = split_contour(contour, self._root_work, n)
        if sides is None:
            return fail(SPLIT_FAILED, best_area * d2)
        d = self.opt.downscale
        a, b = (s * d + self._offset for s in sides)
        return Outline("", best_area * d2, a, b, thr)

    def _touches_edge(self, contour: NDArray[np.float64], w: int, h: int) -> bool:
        """True if the outline runs along the work image's border anywhere but at the root."""
        u, v = contour[:, 0], contour[:, 1]
        on_border = (u <= 0) | (v <= 0) | (u >= w - 1) | (v >= h - 1)
        if not np.any(on_border):
            return False
        ru, rv = self._root_work
        # A mount cut by the ROI at the root is expected: ignore border points near the root.
        far = np.hypot(u[on_border] - ru, v[on_border] - rv) > 2.0 * self._root_reach
        return bool(np.any(far))


def _resample_polyline(points: NDArray[np.float64], n: int) -> NDArray[np.float64]:
    """n points equally spaced in arc length along a polyline (first and last kept)."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    target = np.linspace(0.0, s[-1], n)
    return np.column_stack([np.interp(target, s, points[:, 0]), np.interp(target, s, points[:, 1])])


def _sides(
    contour: NDArray[np.float64], i_root: int, i_tip: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The two boundaries root -> tip of a closed contour split at two indices."""
    c = np.roll(contour, -i_root, axis=0)
    j = (i_tip - i_root) % len(contour)
    side_a = c[: j + 1]
    side_b = np.concatenate([c[j:], c[:1]])[::-1]
    return side_a, side_b


def split_contour(
    contour: NDArray[np.float64], root: NDArray[np.float64], n: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """Split a closed contour (N, 2) at the root and the tip into two boundaries (n, 2) each.

    Returns None when no plausible split exists (too few points, degenerate or lopsided
    sides: an outline broken or merged with something).
    """
    if len(contour) < 8:
        return None
    dist = np.linalg.norm(contour - root, axis=1)
    i_root = int(np.argmin(dist))
    i_tip = int(np.argmax(dist))
    if i_tip == i_root:
        return None
    a, b = _sides(contour, i_root, i_tip)
    if len(a) < 3 or len(b) < 3:
        return None
    a, b = _resample_polyline(a, n), _resample_polyline(b, n)
    # Refine the tip: the farthest point from the root lies on the tip's rounded end but off
    # its axis when the body is bent; the end's extreme along the tip direction is on axis.
    mid = 0.5 * (a + b)
    k = max(2, n // 10)
    # The tip's direction, extrapolated from the body before it: a quadratic through the
    # centerline over 60-90 % of its points, its slope at the end. Not the last points: they
    # lean toward the guessed tip, and over the rounded end the mean of the boundaries
    # crowds (both sides turn across the end while the mean only moves along it).
    idx = np.arange(int(0.6 * n), int(0.9 * n))
    t = idx / (n - 1.0)
    coef = np.polyfit(t, mid[idx], 2)  # (3, 2): one quadratic per coordinate
    direction = 2.0 * coef[0] + coef[1]  # slope at t = 1
    norm = float(np.linalg.norm(direction))
    if norm > 0:
        reach = np.linalg.norm(contour - contour[i_tip], axis=1)
        span = float(np.linalg.norm(a[-1 - k] - b[-1 - k]))  # local width near the tip
        near_tip = reach <= max(span, 2.0)
        proj = np.where(near_tip, contour @ (direction / norm), -np.inf)
        # A pixel contour's extreme is a flat run of several points: take the run's middle
        # (counted from the root, so that the run never wraps around the index origin).
        run = np.flatnonzero(proj >= proj.max() - 0.75)
        offset = np.sort((run - i_root) % len(contour))
        i_tip = int((i_root + offset[len(offset) // 2]) % len(contour))
        if i_tip == i_root:
            return None
        a, b = _sides(contour, i_root, i_tip)
        if len(a) < 3 or len(b) < 3:
            return None
        a, b = _resample_polyline(a, n), _resample_polyline(b, n)
    len_a = float(np.sum(np.linalg.norm(np.diff(a, axis=0), axis=1)))
    len_b = float(np.sum(np.linalg.norm(np.diff(b, axis=0), axis=1)))
    # Bending makes one side longer by about width x bend angle; beyond a third is not a body.
    if min(len_a, len_b) <= 0 or max(len_a, len_b) / min(len_a, len_b) > 1.35:
        return None
    return a, b
