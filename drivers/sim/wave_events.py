"""What protocol version 2 adds to a wave on the simulated device: the START_WAVE checks of
the shape, the DATA flags (the sync output, the emergency stop) and where a wave is cut
short (the e-stop input, a servo stall), by the rules of docs/protocol.md that the compiled
firmware follows too.

The e-stop and a jammed servo are faults of the port's :class:`FaultPlan`, placed on the
stream clock like its other faults (``estop_after``, ``jam_after``), so they hit the same
sample whatever the host did before.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from drivers import protocol as p
from drivers.sim.plant_types import Plant
from drivers.waveform import SHAPES, Waveform

# The device's own last line of defence, far outside any sane request; the host's
# SafetyLimits are the real limits.
HARD_MAX_EXCURSION_RAD = math.radians(90.0)
HARD_MAX_FREQUENCY_HZ = 20.0
# The stall check (docs/protocol.md, "Stall"): measured and commanded angle more than this
# many servo counts apart on every sample for STALL_MS milliseconds.
STALL_COUNTS = 171  # 15.0 degrees (4096 counts per turn)
STALL_MS = 250
CAPABILITIES = (
    p.Capability.SHAPES | p.Capability.SYNC_OUTPUT | p.Capability.ESTOP_INPUT
) | p.Capability.STALL_DETECTION  # no position channel on the tank rig


def wave_of(ws: p.WaveStart) -> Waveform | str:
    """The wave a START_WAVE asks for, or why it is BAD_ARGUMENT."""
    values = (ws.frequency_hz, ws.amplitude_rad, ws.offset_rad, ws.rise_fraction)
    if not all(math.isfinite(v) for v in values):
        return "non-finite wave parameter"
    if not 0 < ws.frequency_hz <= HARD_MAX_FREQUENCY_HZ or ws.amplitude_rad < 0:
        return "frequency or amplitude out of range"
    if abs(ws.offset_rad) + ws.amplitude_rad > HARD_MAX_EXCURSION_RAD:
        return "excursion beyond the end stops"
    if ws.measured_cycles < 1:
        return "measured_cycles must be >= 1"
    if ws.shape >= len(SHAPES):
        return f"unknown wave shape {ws.shape}"
    if not 0.0 < ws.rise_fraction < 1.0 or not 1.0 <= ws.rise_fraction * 65536 + 0.5 < 65536:
        return "rise fraction not in (0, 1)"  # nor one the firmware's 1/65536 steps can hold
    rise = ws.rise_fraction if ws.shape == p.Shape.ASYMMETRIC else 0.5
    return Waveform(
        ws.frequency_hz,
        ws.amplitude_rad,
        ws.offset_rad,
        ws.warmup_cycles,
        ws.measured_cycles,
        SHAPES[ws.shape],
        rise,
    )


def stall_index(cmd: NDArray[np.uint16], meas: NDArray[np.uint16], rate_hz: int) -> int | None:
    """The sample at which the stall check fires (the last one sent), or None: the
    STALL_MS * rate / 1000-th sample in a row with |meas - cmd| > STALL_COUNTS."""
    need = max(1, STALL_MS * rate_hz // 1000)
    far = (np.abs(meas.astype(np.int32) - cmd.astype(np.int32)) > STALL_COUNTS) & (
        meas != p.MEAS_NOT_AVAILABLE
    )
    if far.size < need:
        return None
    # run[k]: how many samples in a row up to k are far (a cumulative sum reset at each near)
    idx = np.arange(far.size)
    last_near = np.maximum.accumulate(np.where(far, -1, idx))
    run = idx - last_near
    hits = np.flatnonzero(run >= need)
    return int(hits[0]) if hits.size else None


@dataclass(frozen=True)
class Cut:
    """Where a wave ends early: its last sample sent, the reason, the error it reports."""

    last: int
    reason: p.WaveEnd
    code: p.ErrorCode
    text: str


def cut_of(
    cmd: NDArray[np.uint16],
    meas: NDArray[np.uint16],
    rate_hz: int,
    estop_k: int | None,
    jam_k: int | None,
) -> Cut | None:
    """The earlier of the e-stop (at sample ``estop_k``) and the stall the check finds once
    the servo jams at sample ``jam_k`` (``meas`` is frozen there, in place)."""
    if jam_k is not None and jam_k < meas.size:
        meas[jam_k:] = meas[jam_k]
    stall_k = stall_index(cmd, meas, rate_hz)
    cuts = []
    if estop_k is not None and estop_k < cmd.size:
        text = "emergency stop: servo parked"
        cuts.append(Cut(estop_k, p.WaveEnd.ESTOP, p.ErrorCode.ESTOP, text))
    if stall_k is not None:
        cuts.append(Cut(stall_k, p.WaveEnd.STALL, p.ErrorCode.STALL, "servo stalled: parked"))
    return min(cuts, key=lambda c: c.last) if cuts else None


def sample_flags(n: int, sync_every: int, cut: Cut | None) -> NDArray[np.uint8]:
    """DATA flags: the sync output lit at samples 0, N, 2N, ... (none for N = 0), and the
    e-stop input asserted at the sample it ends the wave at."""
    flags = np.zeros(n, dtype=np.uint8)
    if sync_every:
        flags[::sync_every] = p.SampleFlag.SYNC
    if cut is not None and cut.reason == p.WaveEnd.ESTOP:
        flags[cut.last] |= p.SampleFlag.ESTOP
    return flags


def sample_at(after_s: float | None, done: bool, stream_s: float, rate_hz: int) -> int | None:
    """The sample of a wave starting at stream time ``stream_s`` that a fault due at
    ``after_s`` (stream clock) hits; None when there is none (or it has fired)."""
    if after_s is None or done:
        return None
    return max(0, math.ceil((after_s - stream_s) * rate_hz - 1e-9))


def tare_means(plant: Plant, rate_hz: int, tag: int, samples: int) -> tuple[float, ...]:
    """TARE's reply: the mean load and pressure counts of ``samples`` samples at rest.

    The rest signal is a zero-amplitude wave of exactly ``samples`` samples, drawn as a
    trial index of its own (2**31 + tag) so its noise is not the trial's noise.
    """
    rest = Waveform(1.0 / (samples / rate_hz), 0.0, 0.0, warmup_cycles=0, measured_cycles=1)
    run = plant.run_waveform(rest, float(rate_hz), (1 << 31) + tag)
    load = np.asarray(run.load_counts, dtype=np.float64)[:samples]
    pressure = np.asarray(run.pressure_counts, dtype=np.float64)[:samples]
    return (float(load.mean()), *pressure.mean(axis=0).tolist())
