"""Opening the rig's serial port (exclusively), reopening it after a loss, and checking who
answers on it.

A device path is opened with pyserial's ``exclusive=True`` (an ``flock``), so a second
process cannot drive the same servo: it gets :class:`~drivers.errors.PortBusyError` before
a byte is sent. URL handlers (``sim://``, ``socket://``) have no such lock to take. A
``usb:SERIAL`` port is looked up by its USB serial number (:mod:`drivers.usb_port`) at every
(re)open, so a replug that renames the device is followed.
"""

from __future__ import annotations

import contextlib
import time
from typing import Any, cast

import serial
from serial.serialutil import SerialException

from drivers import protocol as p
from drivers.calibration import RigCalibration
from drivers.errors import (
    CalibrationMismatchError,
    PortBusyError,
    PortLostError,
    ProtocolError,
    VersionMismatchError,
)
from drivers.rig_settings import RigSettings, SerialLike
from drivers.usb_port import is_usb_port, resolve_usb_port

READ_TIMEOUT_S = 0.05  # the reader thread's read timeout: how fast it notices a stop


def open_port(port: str | SerialLike, baudrate: int) -> tuple[Any, str]:
    """The open port and the name it goes by; ``port`` is a URL, a device path or a port."""
    if isinstance(port, str):
        path = resolve_usb_port(port) if is_usb_port(port) else port
        lock = {} if "://" in path else {"exclusive": True}
        try:
            opened = serial.serial_for_url(path, baudrate=baudrate, timeout=READ_TIMEOUT_S, **lock)
        except (SerialException, ValueError) as exc:
            if "exclusively lock" in str(exc):  # pyserial's flock(LOCK_EX | LOCK_NB) failed
                raise PortBusyError(port) from exc
            raise PortLostError(f"cannot open rig port {port!r}: {exc}") from exc
        return opened, port
    source = str(getattr(port, "port", None) or type(port).__name__)
    port.timeout = READ_TIMEOUT_S
    if not getattr(port, "is_open", True):
        try:
            port.open()
        except (SerialException, OSError) as exc:
            raise PortLostError(f"cannot open rig port {source!r}: {exc}") from exc
    return port, source


def reopen(port: SerialLike, settings: RigSettings, source: str) -> None:
    """Reopen a vanished port with exponential backoff, or raise PortLostError.

    A ``usb:SERIAL`` source is looked up again before each try: the board may come back under
    another name."""
    deadline = time.monotonic() + settings.reconnect_budget_s
    delay = settings.reconnect_backoff_s
    last: Exception | None = None
    while True:
        with contextlib.suppress(SerialException, OSError):
            port.close()
        try:
            if is_usb_port(source):
                cast(Any, port).port = resolve_usb_port(source)  # closed: sets the path only
            port.open()
            return
        except (SerialException, OSError, PortLostError) as exc:
            last = exc
        if time.monotonic() + delay > deadline:
            raise PortLostError(
                f"rig port {source!r} vanished and did not come back within "
                f"reconnect_budget_s={settings.reconnect_budget_s} s (last error: {last})"
            )
        time.sleep(delay)
        delay = min(delay * 2, settings.reconnect_max_backoff_s)


def check_identity(
    ident: p.Identity,
    channels: tuple[str, ...],
    calibration: RigCalibration,
    settings: RigSettings,
) -> None:
    """Refuse a device whose protocol version or layout this rig cannot read."""
    if ident.protocol_version not in p.SUPPORTED_VERSIONS:
        raise VersionMismatchError(ident.protocol_version, p.PROTOCOL_VERSION)
    if len(ident.channels) != len(channels):
        raise ProtocolError(
            f"device streams {len(ident.channels)} pressure channels {ident.channels}, "
            f"this rig is configured for {len(channels)} {channels}"
        )
    if ident.adc_bits != calibration.pressure.adc_bits:
        raise CalibrationMismatchError(
            f"device ADC has {ident.adc_bits} bits (its IDENTIFY) but the calibration states "
            f"pressure.adc_bits {calibration.pressure.adc_bits}: counts would convert to wrong "
            "kPa; leave adc_bits out to take the device's width"
        )
    if settings.sample_rate_hz > ident.max_rate_hz:
        raise ProtocolError(
            f"sample_rate_hz {settings.sample_rate_hz} exceeds the device's maximum "
            f"{ident.max_rate_hz} Hz"
        )
