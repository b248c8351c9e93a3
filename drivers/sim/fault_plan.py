"""What a simulated port is asked to go wrong: the faults of ``sim://`` URLs
(docs/protocol.md), and where in the sample stream the byte faults land.

Times are on the *stream clock* (the device seconds of samples produced since the port was
first opened) except the ``*_for`` and reconnect durations, which are wall seconds: so a
fault hits the same sample whatever the host did in between (drivers/sim/firmware.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

# The longest fault time a simulated port takes (about 11.6 days, far beyond any trial):
# beyond it the stream arithmetic (seconds x sample rate, as a whole count) overflows.
MAX_FAULT_S = 1e6


@dataclass(frozen=True)
class FaultPlan:
    """Faults to inject; times on the stream clock except the *_for/reconnect durations."""

    seed: int = 0
    garbage: float = 0.0  # fraction of DATA bytes corrupted
    drop: float = 0.0  # fraction of DATA frames dropped
    stall_after_s: float | None = None
    stall_for_s: float = 1.0  # wall seconds of silence; the samples in it are lost
    disconnect_after_s: float | None = None
    reconnect_after_s: float | None = None  # wall seconds until the port can be reopened
    estop_after_s: float | None = None  # the e-stop input asserted (protocol v2)
    estop_for_s: float = 1.0  # wall seconds it stays asserted
    jam_after_s: float | None = None  # the servo jams where it is: the stall check fires

    def __post_init__(self) -> None:
        for name in ("garbage", "drop"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v < 1.0):
                raise ValueError(f"FaultPlan.{name} must be in [0, 1), got {v!r}")
        for name in (
            "stall_after_s",
            "stall_for_s",
            "disconnect_after_s",
            "reconnect_after_s",
            "estop_after_s",
            "estop_for_s",
            "jam_after_s",
        ):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and 0.0 <= v <= MAX_FAULT_S):
                raise ValueError(f"FaultPlan.{name} must be in [0, {MAX_FAULT_S:g}] s, got {v!r}")


def fault_positions(rng: np.random.Generator, total: int, fraction: float) -> NDArray[np.int64]:
    """Sorted byte positions, each byte hit independently with probability ``fraction``.

    A Bernoulli process drawn as geometric gaps: memory in the number of hits, not of bytes.
    """
    if fraction <= 0 or total == 0:
        return np.zeros(0, dtype=np.int64)
    chunks: list[NDArray[np.int64]] = []
    last = -1
    batch = int(total * fraction + 6 * math.sqrt(total * fraction) + 16)
    while last < total:
        pos = last + np.cumsum(rng.geometric(fraction, size=batch))
        chunks.append(pos[pos < total])
        last = int(pos[-1])
    return np.concatenate(chunks).astype(np.int64)
