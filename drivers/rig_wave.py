"""What the host sends to start a wave, for the device it speaks to, and what it makes of the
device's errors (docs/protocol.md, sections 4 and 7).

A version-2 device takes the wave's shape, rise fraction and sync interval; a version-1
board (already flashed in a lab) plays the triangle only, with no sync output: a wave asking
for more is refused here, before anything is sent (:class:`DeviceCapabilityError`). The
device's ESTOP and STALL errors become their own types, so a caller can tell an emergency
stop from a stalled servo from any other device error.
"""

from __future__ import annotations

from drivers import protocol as p
from drivers.errors import (
    DeviceCapabilityError,
    DeviceError,
    EmergencyStopError,
    ServoStallError,
)
from drivers.waveform import SHAPES, Waveform

_TYPED: dict[int, type[DeviceError]] = {
    p.ErrorCode.ESTOP: EmergencyStopError,
    p.ErrorCode.STALL: ServoStallError,
}
# WAVE_DONE reasons that mean the wave was cut by one of those, and the error they raise.
CUT_BY: dict[int, int] = {p.WaveEnd.ESTOP: p.ErrorCode.ESTOP, p.WaveEnd.STALL: p.ErrorCode.STALL}
_MAX_SYNC_EVERY = 0xFFFF


def device_error(code: int, text: str) -> DeviceError:
    """The error for a device's ERROR or NAK ``code``: its own type for ESTOP and STALL."""
    return _TYPED.get(code, DeviceError)(code, p.error_name(code), text)


def wave_start(
    waveform: Waveform, tag: int, sync_every: int, ident: p.Identity | None
) -> tuple[p.WaveStart, int]:
    """(the START_WAVE request, the protocol version to pack it in) for the device ``ident``;
    DeviceCapabilityError when the device cannot play what is asked."""
    if not 0 <= sync_every <= _MAX_SYNC_EVERY:
        raise ValueError(f"sync_every must be in 0..{_MAX_SYNC_EVERY}, got {sync_every!r}")
    version = ident.protocol_version if ident is not None else p.PROTOCOL_VERSION
    caps = ident.capabilities if ident is not None else 0
    name = ident.firmware if ident is not None else "the device"
    if waveform.shape != "triangle" and not caps & p.Capability.SHAPES:
        raise DeviceCapabilityError(
            f"the rig's firmware {name!r} (protocol version {version}) plays the triangle only; "
            f"this wave asks for the shape {waveform.shape!r}"
        )
    if sync_every and not caps & p.Capability.SYNC_OUTPUT:
        raise DeviceCapabilityError(
            f"the rig's firmware {name!r} (protocol version {version}) has no sync output; "
            f"this wave asks for a sync every {sync_every} samples"
        )
    start = p.WaveStart(
        waveform.frequency_hz,
        waveform.amplitude_rad,
        waveform.offset_rad,
        waveform.warmup_cycles,
        waveform.measured_cycles,
        int(tag),
        SHAPES.index(waveform.shape),
        waveform.rise_fraction,
        int(sync_every),
    )
    return start, version


def raise_if_cut(done: p.WaveDone | None, errors: list[tuple[int, str]], recording: object) -> None:
    """Raise EmergencyStopError or ServoStallError, the ``recording`` attached, when the wave
    ended for either (WAVE_DONE reason ESTOP or STALL)."""
    cut = CUT_BY.get(done.reason) if done is not None else None
    if cut is None:
        return
    text = next((t for c, t in errors if c == cut), "the device ended the wave")
    error = device_error(cut, text)
    error.recording = recording
    raise error
