"""What the serial rig driver is configured with, and what it needs of a port.

:class:`RigSettings` holds the driver's timing and fault thresholds; :class:`SerialLike` is
the port it drives (pyserial's ``Serial``, or a scripted test port).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, fields
from typing import Protocol

from drivers import protocol as p


class SerialLike(Protocol):
    """What the driver needs of a port: pyserial's Serial, or a scripted test port."""

    timeout: float | None
    is_open: bool

    def read(self, size: int = 1) -> bytes: ...
    def write(self, data: bytes) -> int | None: ...
    def open(self) -> None: ...
    def close(self) -> None: ...

    @property
    def in_waiting(self) -> int: ...


@dataclass(frozen=True)
class RigSettings:
    """Timing and fault thresholds of the driver (wall-clock seconds unless named)."""

    sample_rate_hz: int = 1000
    baudrate: int = 1_000_000  # an exact divisor of a 16 MHz crystal (docs/protocol.md)
    command_timeout_s: float = 0.3
    command_retries: int = 3
    heartbeat_interval_s: float = 0.2  # well inside the device's 1 s watchdog
    stall_timeout_s: float = 0.25
    stall_abort_s: float = 2.0
    reconnect_backoff_s: float = 0.05  # first wait; doubles up to reconnect_max_backoff_s
    reconnect_max_backoff_s: float = 1.0
    reconnect_budget_s: float = 5.0
    # What a recording may lose and still be scored (measured: docs/protocol.md, section
    # "What counts as a valid recording"): scattered losses barely move the estimate, a
    # long gap does.
    max_dropped_fraction: float = 0.10
    max_gap_s: float = 0.02
    tare_samples: int = p.TARE_SAMPLES_DEFAULT
    park_after_run: bool = True

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool):
                continue
            zero_ok = f.name in ("max_dropped_fraction", "max_gap_s") and v == 0
            if not zero_ok and not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"RigSettings.{f.name} must be a finite number > 0, got {v!r}")
        if not 1 <= self.sample_rate_hz <= 0xFFFF:
            raise ValueError(
                f"RigSettings.sample_rate_hz must be in 1..65535, got {self.sample_rate_hz}"
            )
        if self.max_dropped_fraction >= 1:
            raise ValueError(
                f"RigSettings.max_dropped_fraction must be < 1, got {self.max_dropped_fraction}"
            )
        if self.stall_abort_s < self.stall_timeout_s:
            raise ValueError("RigSettings.stall_abort_s must be >= stall_timeout_s")


@dataclass(frozen=True)
class TareResult:
    load_offset_counts: float
    pressure_kpa: tuple[float, ...]


def check_trial_index(trial_index: int) -> None:
    """A trial index is the wave's tag: a uint32 on the wire, of which the simulator keeps
    2**31 and above for its tares."""
    integral = isinstance(trial_index, numbers.Integral) and not isinstance(trial_index, bool)
    if not integral or not 0 <= trial_index < 1 << 31:
        raise ValueError(f"trial_index must be an integer in [0, 2**31), got {trial_index!r}")
