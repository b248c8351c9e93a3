"""Typed errors of the rig drivers, one per kind of trouble, so callers can tell them apart.

The three kinds of device trouble stay separate (DynamixelSDK's RX_TIMEOUT vs RX_CORRUPT,
pyserial's disconnect): nothing arrived (:class:`StallError`), something wrong arrived
(:class:`ProtocolError`), the port went away (:class:`PortLostError`). A request the rig
must not play is refused before anything is sent (:class:`SafetyLimitError`).
"""

from __future__ import annotations


class RigError(Exception):
    """Base of every error the rig drivers raise."""


class ProtocolError(RigError):
    """The device sent something the protocol does not allow (malformed or unexpected reply)."""


class CalibrationMismatchError(ProtocolError):
    """The calibration states a value the device itself reports otherwise (IDENTIFY):
    not a link fault, a setting to change."""


class VersionMismatchError(ProtocolError):
    """The device speaks another protocol version than this driver."""

    def __init__(self, device_version: int, host_version: int) -> None:
        super().__init__(
            f"device speaks protocol version {device_version}, this driver speaks "
            f"{host_version} (and 1): update the firmware or the driver"
        )
        self.device_version = device_version
        self.host_version = host_version


class StallError(RigError):
    """Nothing arrived from the device within the timeout (the device or its link hung).

    ``samples_received`` counts the samples of the wave in flight that did arrive; it is 0
    when a command went unanswered. A stall without any data means the rig is gone, not
    that the trial went wrong (the campaign runner keeps the two apart).
    """

    def __init__(self, message: str, samples_received: int = 0) -> None:
        super().__init__(message)
        self.samples_received = samples_received


class PortLostError(RigError):
    """The serial port vanished and did not come back within the reconnect budget."""


class ReaderFailedError(PortLostError):
    """The thread reading the port died of an unexpected error (a bug in a port driver or in
    the frame handling): nothing more will arrive, so the rig is lost, reported at once
    rather than waited on. The original error is the ``__cause__``."""


class PortBusyError(PortLostError):
    """The serial port is held by another process (it is opened exclusively, so two programs
    never drive one servo); raised on opening, before a byte is sent."""

    def __init__(self, port: str) -> None:
        super().__init__(
            f"cannot open rig port {port!r}: held by another process (another process has "
            "it open; stop that program or choose another port)"
        )
        self.port = port


class DeviceError(RigError):
    """The device reported an error (an ERROR frame, or a NAK refusing a command).
    ``recording``: the (invalid) recording of a wave the error cut short, where there is one."""

    recording: object | None = None

    def __init__(self, code: int, name: str, text: str) -> None:
        super().__init__(f"device error {code} ({name}): {text}")
        self.code = code
        self.name = name
        self.text = text


class SafetyLimitError(RigError):
    """A waveform outside the rig's safety limits; raised before anything is sent."""

    def __init__(self, limit: str, value: float, allowed: float, unit: str) -> None:
        # Enough digits that the two numbers differ (a rounding error over reads 600.00002).
        digits = next((d for d in range(6, 17) if f"{value:.{d}g}" != f"{allowed:.{d}g}"), 17)
        super().__init__(
            f"waveform refused by safety limit {limit}: {value:.{digits}g} {unit} is beyond "
            f"the allowed {allowed:.{digits}g} {unit}"
        )
        self.limit = limit
        self.value = value
        self.allowed = allowed
        self.unit = unit


class EmergencyStopError(DeviceError):
    """The rig's emergency-stop input is (or was) asserted (device error ESTOP, protocol v2):
    the wave ended, the servo parked, and the device refuses a wave until it is released."""


class ServoStallError(DeviceError):
    """The servo did not follow its goal (device error STALL, protocol v2): the wave ended and
    the servo parked."""


class DeviceCapabilityError(RigError):
    """A wave asks for what the connected device cannot do (a shape or the sync output of
    protocol version 2 on a version-1 board, say); raised before anything is sent."""
