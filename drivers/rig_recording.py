"""A trial's DATA samples as a :class:`~drivers.recording.Recording`, judged as they are built.

The device's own microsecond stamps give the clock; every reason a recording cannot be
scored (lost samples, a long gap, stamps off the sample grid, an untared load cell, ...) is
named in its quality, never hidden in the numbers (docs/protocol.md, "What counts as a
valid recording").
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from drivers import protocol as p
from drivers.calibration import LoadCellCalibration, RigCalibration
from drivers.recording import GroundTruth, Recording, RecordingQuality
from drivers.rig_settings import RigSettings
from drivers.waveform import Waveform


def end_reasons(
    done: p.WaveDone | None, errors: list[tuple[int, str]], stalls: int, stall_timeout_s: float
) -> list[str]:
    """Why a wave that ended is invalid: an early end, device errors, stalls."""
    reasons: list[str] = []
    if done is not None and done.reason != p.WaveEnd.COMPLETED:
        reason = done.reason
        name = p.WaveEnd(reason).name if reason in set(p.WaveEnd) else f"reason code {reason}"
        reasons.append(f"wave ended early: {name}")
    for code, text in errors:
        reasons.append(f"device reported {p.error_name(code)}: {text}")
    if stalls:
        reasons.append(f"{stalls} stall(s): no frame for more than {stall_timeout_s} s")
    return reasons


def longest_gap(sample_index: NDArray[np.int64], n_expected: int) -> int:
    """The longest run of missing samples, counting lost ones at either end.

    ``sample_index`` holds the received samples' indices k (t = k / rate) in order; the
    device announced samples 0 .. n_expected - 1.
    """
    if n_expected <= 0:
        return 0
    bounds = np.concatenate(([-1], sample_index, [n_expected]))
    return int(max(np.max(np.diff(bounds)) - 1, 0))


def sample_times_us(
    arr: NDArray[np.void],
    t0_us: int,
    n_expected: int,
    settings: RigSettings,
    reasons: list[str],
) -> NDArray[np.int64]:
    """Each sample's time after sample 0 (us, from the device's stamps); the reasons the
    timing or the losses make the recording invalid are appended to ``reasons``."""
    rate = float(settings.sample_rate_hz)
    stamps = arr["t_us"].astype(np.int64)
    # uint32 microsecond stamps: each step is the forward distance mod 2**32.
    steps = np.diff(np.concatenate(([t0_us], stamps))) & 0xFFFFFFFF
    rel_us: NDArray[np.int64] = np.cumsum(steps)
    index = rel_us * rate / 1e6
    if arr.size and not np.all(np.diff(rel_us) > 0):
        reasons.append("device timestamps do not increase: samples out of order")
    if arr.size and np.max(np.abs(index - np.rint(index))) > 0.05:
        reasons.append("device timestamps off the sample grid")
    dropped = max(n_expected - int(arr.size), 0)
    fraction = dropped / n_expected if n_expected else 0.0
    if n_expected == 0:
        reasons.append("the device played no samples")
    if fraction > settings.max_dropped_fraction:
        reasons.append(
            f"{dropped} of {n_expected} samples lost ({fraction:.2%} > "
            f"max_dropped_fraction {settings.max_dropped_fraction:.2%})"
        )
    gap = longest_gap(np.rint(index).astype(np.int64), n_expected)
    if gap / rate > settings.max_gap_s + 1e-9:
        reasons.append(
            f"{gap} samples in a row lost ({gap / rate * 1e3:.4g} ms > max_gap_s "
            f"{settings.max_gap_s * 1e3:.4g} ms)"
        )
    return rel_us


def build_recording(
    payload: bytes,
    waveform: Waveform,
    t0_us: int,
    n_expected: int,
    reasons: list[str],
    *,
    settings: RigSettings,
    calibration: RigCalibration,
    load_calibration: LoadCellCalibration,
    tared: bool,
    truth: GroundTruth | None,
    length_m: float,
    channels: tuple[str, ...],
    source: str,
    counts: dict[str, int],
) -> Recording:
    """The recording of the DATA payloads ``payload`` (concatenated), in SI.

    Args:
        t0_us, n_expected: the START_WAVE reply (sample 0's stamp, the samples announced).
        reasons: why the trial is invalid so far; this adds what the samples show.
        load_calibration: the load cell's calibration with the tare applied.
        counts: the link's fault counters for the trial (stalls, CRC errors, ...).
    """
    cal, rate = calibration, float(settings.sample_rate_hz)
    arr = np.frombuffer(payload, dtype=p.DATA_DTYPE)
    rel_us = sample_times_us(arr, t0_us, n_expected, settings, reasons)
    received = int(arr.size)
    pressure_counts = arr["p"].astype(np.int32).reshape(-1, 3)
    if received and pressure_counts.max() > cal.pressure.full_scale_counts:
        reasons.append("pressure counts beyond the ADC's full scale")
    if not tared:
        reasons.append("load cell never tared: thrust has no zero")
    t_s = rel_us / 1e6
    commanded = cal.servo.to_rad(arr["cmd"])
    unmeasured = arr["meas"] == p.MEAS_NOT_AVAILABLE
    measured = np.where(unmeasured, commanded, cal.servo.to_rad(arr["meas"]))
    if unmeasured.any():
        reasons.append(
            f"{int(unmeasured.sum())} samples without a measured servo angle (no "
            "potentiometer: meas_counts 0xFFFF); the commanded angle stands in"
        )
    steady = t_s >= waveform.warmup_cycles / waveform.frequency_hz
    tracking = float(np.max(np.abs(commanded - measured)[steady])) if steady.any() else 0.0
    quality = RecordingQuality(
        frames_expected=int(n_expected),
        frames_received=received,
        frames_dropped=max(n_expected - received, 0),
        servo_tracking_error_rad=tracking,
        valid=not reasons,
        reasons=tuple(reasons),
        **counts,
    )
    flags, position = arr["flags"], arr["position"]
    return Recording(
        sample_flags=flags.astype(np.uint8) if flags.any() else None,
        position_counts=(
            position.astype(np.int32) if (position != p.POSITION_NOT_AVAILABLE).any() else None
        ),
        t_s=t_s.astype(np.float64),
        commanded_angle_rad=commanded,
        measured_angle_rad=measured,
        pressure_kpa=cal.pressure.to_kpa(pressure_counts),
        thrust_n=load_calibration.to_newton(arr["load"]),
        pressure_counts=pressure_counts,
        load_counts=arr["load"].astype(np.int32),
        sample_rate_hz=rate,
        waveform=waveform,
        length_m=length_m,
        channels=channels,
        quality=quality,
        truth=truth,
        source=source,
    )
