"""What a rig hands back for one trial: a Recording on the device's own clock.

Value types are frozen dataclasses holding numpy arrays; nothing downstream reaches
back into a driver. Units are SI; raw counts are kept beside the converted values so a
trial can be re-converted or re-scored later from what the device actually sent.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from drivers.waveform import Waveform

PRESSURE_CHANNELS: tuple[str, ...] = ("p1", "p2", "p3")


@dataclass(frozen=True)
class RecordingQuality:
    """Fault counts and the verdict on a recording. ``valid`` False means: do not score it."""

    frames_expected: int = 0
    frames_received: int = 0
    frames_dropped: int = 0  # sequence gaps
    crc_errors: int = 0  # frames rejected by checksum or framing
    resyncs: int = 0  # times the parser skipped bytes to find a frame start
    stalls: int = 0  # timeouts with no frame
    reconnects: int = 0  # port vanished and came back
    servo_tracking_error_rad: float = 0.0  # max |commanded - measured| in steady state
    valid: bool = True
    reasons: tuple[str, ...] = ()


@dataclass(frozen=True)
class GroundTruth:
    """The simulator's knowledge of the true shape and metrics of a trial (None on hardware).

    ``t_s`` is the camera clock (60 fps on the twin), ``q`` the affine fit (m, 2) of the true
    centerline in the root frame, ``poly_c`` the polynomial fit (m, 3) = c1, c2, c3, and
    ``base_angle_rad`` the servo's actual angle at those instants.
    """

    t_s: NDArray[np.float64]
    q: NDArray[np.float64]
    poly_c: NDArray[np.float64]
    base_angle_rad: NDArray[np.float64]
    twi: float
    tip_deflection_rad: float
    thrust_mean_n: float
    extra: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Recording:
    """One trial as the device recorded it. Time is device time (s) from the wave's start."""

    t_s: NDArray[np.float64]  # (n,)
    commanded_angle_rad: NDArray[np.float64]  # (n,)
    measured_angle_rad: NDArray[np.float64]  # (n,)
    pressure_kpa: NDArray[np.float64]  # (n, 3), absolute pressure
    thrust_n: NDArray[np.float64]  # (n,), tared
    pressure_counts: NDArray[np.int32]  # (n, 3), raw ADC counts as sent
    load_counts: NDArray[np.int32]  # (n,), raw load-cell counts as sent
    sample_rate_hz: float
    waveform: Waveform
    length_m: float = 0.22
    channels: tuple[str, ...] = PRESSURE_CHANNELS
    quality: RecordingQuality = field(default_factory=RecordingQuality)
    truth: GroundTruth | None = None
    source: str = ""  # e.g. the port URL, for provenance
    # Protocol v2's per-sample DATA flags (bit 0 sync output lit, bit 1 e-stop asserted) and
    # position-channel counts; None where they carry nothing (no flag set; no position).
    sample_flags: NDArray[np.uint8] | None = None  # (n,)
    position_counts: NDArray[np.int32] | None = None  # (n,)

    def __post_init__(self) -> None:
        n = self.t_s.shape[0]
        shapes = {
            "commanded_angle_rad": (n,),
            "measured_angle_rad": (n,),
            "pressure_kpa": (n, len(self.channels)),
            "thrust_n": (n,),
            "pressure_counts": (n, len(self.channels)),
            "load_counts": (n,),
        }
        for name in ("sample_flags", "position_counts"):
            if getattr(self, name) is not None:
                shapes[name] = (n,)
        if self.t_s.ndim != 1:
            raise ValueError(f"Recording.t_s must be 1-D, got shape {self.t_s.shape}")
        for name, expected in shapes.items():
            got = getattr(self, name).shape
            if got != expected:
                raise ValueError(f"Recording.{name} has shape {got}, expected {expected}")
