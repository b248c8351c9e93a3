"""Putting the camera's clock on the device's clock.

The camera and the microcontroller start at different instants; their clocks are related by
``t_device = t_camera + offset`` (the rates are taken as equal: a camera at 60 fps and a
crystal-clocked microcontroller drift by well under a frame over a few minutes; see
docs/labelling.md). Two ways to find ``offset``:

- ``offset_from_angles``: cross-correlate the base angle seen in the video (the root
  segment's lab angle, one value per frame) with the servo angle the device measured.
  A coarse search over whole frames (normalised cross-correlation on the camera's grid,
  by FFT) is refined below a frame by minimising the squared difference over a continuous
  offset (the recording is interpolated at the shifted frame times), with a constant
  angle bias fitted alongside (the camera's hanging direction is never exactly the servo's
  zero). Randomised amplitudes (as the paper's training runs use) make the peak unique;
  a strictly periodic wave is ambiguous by whole periods, so give ``max_offset_s``.
- ``offset_from_event``: a sync event both clocks saw (a LED flash in frame ``k`` that the
  firmware timestamped at ``t``): ``offset = t - k / fps``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray


@dataclass(frozen=True)
class SyncResult:
    offset_s: float  # t_device = t_camera + offset_s
    method: str  # "angle-xcorr" or "event"
    correlation: float = float("nan")  # normalised correlation at the optimum (xcorr only)
    angle_bias_rad: float = 0.0  # video angle minus servo angle (xcorr only)
    rms_rad: float = float("nan")  # residual after alignment (xcorr only)
    frames_used: int = 0

    def to_device(self, t_camera_s: ArrayLike) -> NDArray[np.float64]:
        return np.asarray(t_camera_s, dtype=np.float64) + self.offset_s


def offset_from_event(frame_index: int, fps: float, device_time_s: float) -> SyncResult:
    """Offset from one event seen in frame ``frame_index`` and stamped ``device_time_s``."""
    if frame_index < 0:
        raise ValueError(f"frame_index must be >= 0, got {frame_index!r}")
    if not fps > 0:
        raise ValueError(f"fps must be > 0, got {fps!r}")
    if not np.isfinite(device_time_s):
        raise ValueError(f"device_time_s must be finite, got {device_time_s!r}")
    return SyncResult(offset_s=float(device_time_s - frame_index / fps), method="event")


def _check_series(name: str, t: NDArray[np.float64], y: NDArray[np.float64]) -> None:
    if t.ndim != 1 or y.shape != t.shape:
        raise ValueError(f"{name}: times and angles must be 1-D of equal length")
    if t.size >= 2 and np.any(np.diff(t) <= 0):
        raise ValueError(f"{name}: times must be strictly increasing")


def offset_from_angles(
    camera_t_s: ArrayLike,
    video_angle_rad: ArrayLike,
    device_t_s: ArrayLike,
    device_angle_rad: ArrayLike,
    max_offset_s: float | None = None,
    min_overlap: float = 0.5,
) -> SyncResult:
    """Offset that best aligns the video's base angle with the device's servo angle.

    ``camera_t_s`` are frame times on the camera clock (frame index / fps, equally spaced);
    ``video_angle_rad`` may be NaN for flagged frames. ``max_offset_s`` bounds ``|offset|``
    (None: any offset leaving at least ``min_overlap`` of the frames on the recording).
    """
    from scipy.optimize import minimize_scalar

    tc = np.asarray(camera_t_s, dtype=np.float64)
    va = np.asarray(video_angle_rad, dtype=np.float64)
    td = np.asarray(device_t_s, dtype=np.float64)
    da = np.asarray(device_angle_rad, dtype=np.float64)
    _check_series("camera", tc, va)
    _check_series("device", td, da)
    if not np.all(np.isfinite(td)) or not np.all(np.isfinite(da)):
        raise ValueError("device_t_s / device_angle_rad contain NaN or inf")
    good = np.isfinite(va)
    if good.sum() < 10:
        raise ValueError(f"video_angle_rad: only {int(good.sum())} usable frames, need >= 10")
    if td.size < 10:
        raise ValueError("device recording is too short to synchronise (< 10 samples)")
    if not 0 < min_overlap <= 1:
        raise ValueError(f"min_overlap must be in (0, 1], got {min_overlap!r}")
    dt = float(np.median(np.diff(tc)))
    coarse = _coarse_offset(tc, va, good, td, da, dt, max_offset_s, min_overlap)

    tg, vg = tc[good], va[good]

    def misfit(offset: float) -> float:
        t = tg + offset
        inside = (t >= td[0]) & (t <= td[-1])
        if inside.sum() < 10:
            return np.inf
        r = vg[inside] - np.interp(t[inside], td, da)
        r = r - r.mean()  # the constant bias, solved in closed form
        return float(np.mean(r * r))

    res = minimize_scalar(
        misfit,
        bounds=(coarse - 1.5 * dt, coarse + 1.5 * dt),
        method="bounded",
        options={"xatol": 1e-6 * dt},
    )
    offset = float(res.x)
    t = tg + offset
    inside = (t >= td[0]) & (t <= td[-1])
    ref = np.interp(t[inside], td, da)
    r = vg[inside] - ref
    bias = float(r.mean())
    corr = float(np.corrcoef(vg[inside], ref)[0, 1])
    return SyncResult(
        offset_s=offset,
        method="angle-xcorr",
        correlation=corr,
        angle_bias_rad=bias,
        rms_rad=float(np.sqrt(np.mean((r - bias) ** 2))),
        frames_used=int(inside.sum()),
    )


def _coarse_offset(
    tc: NDArray[np.float64],
    va: NDArray[np.float64],
    good: NDArray[np.bool_],
    td: NDArray[np.float64],
    da: NDArray[np.float64],
    dt: float,
    max_offset_s: float | None,
    min_overlap: float,
) -> float:
    """The offset to within one frame: the best of all allowed lags of an FFT correlation."""
    from scipy.signal import correlate

    # Coarse: both series on the camera's grid, gaps filled, means removed, FFT correlation.
    v = np.interp(tc, tc[good], va[good])
    v = v - v.mean()
    grid = np.arange(td[0], td[-1], dt)
    g = np.interp(grid, td, da)
    g = g - g.mean()
    full = correlate(g, v, mode="full", method="fft")
    ones = correlate(np.ones_like(g), np.ones_like(v), mode="full", method="fft")
    lags = np.arange(-(v.size - 1), g.size)  # g[k + lag] ~ v[k]
    offsets = grid[0] + lags * dt - tc[0]
    overlap = np.rint(ones).astype(int)
    allowed = overlap >= max(10, int(min_overlap * v.size))
    if max_offset_s is not None:
        allowed &= np.abs(offsets) <= max_offset_s
    if not np.any(allowed):
        raise ValueError("no offset leaves enough frames on the recording to synchronise")
    score = np.where(allowed, full / np.maximum(overlap, 1), -np.inf)
    return float(offsets[int(np.argmax(score))])
