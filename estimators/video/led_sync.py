"""The camera's clock from the rig's sync LED (protocol v2: ``START_WAVE sync_every``).

The firmware lights an LED in view of the camera during samples 0, N, 2N, ... of every wave
and flags those samples in its DATA frames, so both clocks saw the same flashes. A flash
lasts one sample (1 ms at 1 kHz): the frame whose exposure holds it brightens by the
fraction of the exposure it was lit, which is plenty for an LED against the dark tank.

Matching: a wave's flash train is periodic, so one flash alone does not say which video
flash it is; but a session's waves are separated by rests that are no whole number of flash
periods, so exactly one placement puts every flash of the recording on a bright frame with
no bright frame between them left over. Each candidate offset (every pairing of a recording
flash with a video flash) is scored by matched flashes minus unexplained video flashes in
the recording's span; the best one's matches then pin the offset to the intersection of
their exposure windows (to well under a frame with a few dozen flashes).

Convention (the pipeline's): frame ``k`` is at camera time ``k / fps``, its exposure the
frame period centred on it; ``t_device = t_camera + offset``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from estimators.video.sync import SyncResult

MIN_FLASHES = 3  # fewer matched flashes than this is no synchronisation
_BRIGHT_MADS = 8.0  # a flash: this many median absolute deviations above the median


def led_brightness(
    frame: NDArray[np.uint8], centre_px: tuple[float, float], radius_px: float
) -> float:
    """Mean gray level of the disk around the LED (0-255)."""
    height, width = frame.shape[:2]
    u0, v0 = centre_px
    r = int(np.ceil(radius_px))
    us = slice(max(0, int(u0) - r), min(width, int(u0) + r + 1))
    vs = slice(max(0, int(v0) - r), min(height, int(v0) + r + 1))
    patch = frame[vs, us].astype(np.float64)
    if patch.size == 0:
        raise ValueError(f"sync_led_px {centre_px} is outside the {width}x{height} picture")
    vv, uu = np.mgrid[vs, us]
    inside = (uu - u0) ** 2 + (vv - v0) ** 2 <= radius_px**2
    return float(patch[inside].mean()) if inside.any() else float(patch.mean())


def flash_frames(brightness: ArrayLike) -> NDArray[np.int64]:
    """Indices of the frames where the LED shows: well above the LED spot's usual level."""
    b = np.asarray(brightness, dtype=np.float64)
    median = float(np.median(b))
    spread = float(np.median(np.abs(b - median))) or 1.0
    return np.flatnonzero(b > median + max(_BRIGHT_MADS * spread, 4.0))


def device_flash_times(t_s: ArrayLike, sync_on: ArrayLike) -> NDArray[np.float64]:
    """Device times of the flagged samples (a flash is one sample)."""
    return np.asarray(t_s, dtype=np.float64)[np.asarray(sync_on, dtype=bool)]


def _score(
    offset: float, flashes_s: NDArray[np.float64], video_s: NDArray[np.float64], half: float
) -> int:
    cam = flashes_s - offset
    pos = np.clip(np.searchsorted(video_s, cam), 1, len(video_s) - 1)
    near = np.minimum(np.abs(video_s[pos] - cam), np.abs(video_s[pos - 1] - cam))
    matched = int(np.sum(near <= half))
    # Unexplained flashes count from a period before the first to one after the last: the
    # device was not flashing there (the rests between waves are longer; the plan checks).
    period = float(np.median(np.diff(flashes_s)))
    reach = period + half  # the neighbour a misplaced train would have, one period out
    inside = np.sum((video_s >= cam[0] - reach) & (video_s <= cam[-1] + reach))
    return matched - int(inside - matched)


def offset_from_flashes(
    flash_frame_index: ArrayLike, fps: float, device_flash_s: ArrayLike
) -> SyncResult:
    """``t_device = t_camera + offset`` from the flashes the video and the device saw."""
    frames = np.sort(np.asarray(flash_frame_index, dtype=np.float64))
    device = np.sort(np.asarray(device_flash_s, dtype=np.float64))
    if device.size < MIN_FLASHES:
        raise ValueError(
            f"the recording flags {device.size} sync flashes, need {MIN_FLASHES} (record with "
            "sync_every > 0 and a wave long enough for three)"
        )
    if frames.size < MIN_FLASHES:
        raise ValueError(
            f"the video shows {frames.size} LED flashes, need {MIN_FLASHES}: check "
            "sync_led_px / sync_led_radius_px in the calibration and that the LED is in view"
        )
    video = frames / fps
    half = 0.5 / fps
    candidates = (device[:, None] - video[None, :]).ravel()
    scores = np.array([_score(o, device, video, half) for o in candidates])
    best = float(candidates[int(np.argmax(scores))])
    # The matched pairs: each flash lies inside its frame's exposure window.
    cam = device - best
    nearest = np.abs(video[None, :] - cam[:, None]).argmin(axis=1)
    matched = np.abs(video[nearest] - cam) <= half
    if matched.sum() < MIN_FLASHES:
        raise ValueError(f"only {int(matched.sum())} of the recording's flashes match the video's")
    low = np.max(device[matched] - video[nearest[matched]] - half)
    high = np.min(device[matched] - video[nearest[matched]] + half)
    offset = 0.5 * (low + high) if low <= high else best
    return SyncResult(offset_s=float(offset), method="led", frames_used=int(matched.sum()))
