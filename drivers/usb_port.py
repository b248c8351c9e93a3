"""Finding a rig by its USB serial number (``port: usb:SERIAL``), so a replug that renames the
port (``/dev/ttyACM0`` -> ``/dev/ttyACM1``, ``COM3`` -> ``COM5``) is followed.

A USB serial adapter or an Arduino-class board reports a serial number that stays with the
board. Two places know which device path carries it, and both are asked each time the port
is (re)opened, so a renamed port is found again:

1. udev's ``/dev/serial/by-id/`` links (Linux): ``usb-VENDOR_PRODUCT_SERIAL-ifNN`` -> the tty.
   The directory can be moved with ``TENTACLE_SERIAL_BY_ID`` (a udev rule that writes its
   links elsewhere, or a test that builds one over pseudo-terminals).
2. pyserial's port list (Linux sysfs, macOS IOKit, Windows SetupAPI): a port whose
   ``serial_number`` is SERIAL.

``tentacle rig ports`` lists what both see, with the ``usb:`` name to write.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from drivers.errors import PortLostError

USB_PREFIX = "usb:"
BY_ID_ENV = "TENTACLE_SERIAL_BY_ID"
DEFAULT_BY_ID = "/dev/serial/by-id"


@dataclass(frozen=True)
class SerialPortSeen:
    """One serial port the machine has: its device path, its serial number, where it was seen."""

    device: str
    serial_number: str
    description: str
    seen_by: str  # "by-id" or "pyserial"

    @property
    def usb_name(self) -> str:
        return f"{USB_PREFIX}{self.serial_number}" if self.serial_number else ""


def is_usb_port(port: str) -> bool:
    return port.startswith(USB_PREFIX)


def usb_serial(port: str) -> str:
    """SERIAL of ``usb:SERIAL``; ValueError when it is empty or has a path separator."""
    serial_number = port[len(USB_PREFIX) :]
    if not serial_number or "/" in serial_number or "\\" in serial_number:
        raise ValueError(
            f"expected usb:SERIAL with the board's USB serial number (see `tentacle rig ports`), "
            f"got {port!r}"
        )
    return serial_number


def by_id_dir() -> Path:
    return Path(os.environ.get(BY_ID_ENV) or DEFAULT_BY_ID)


def _serial_of_by_id_name(name: str) -> str:
    """The serial number in udev's ``usb-VENDOR_PRODUCT_SERIAL-ifNN`` link name."""
    stem = name.rsplit("-if", 1)[0] if "-if" in name else name
    return stem.rsplit("_", 1)[-1] if "_" in stem else ""


def _seen_by_id() -> list[SerialPortSeen]:
    folder = by_id_dir()
    if not folder.is_dir():
        return []
    seen = []
    for link in sorted(folder.iterdir()):
        target = os.path.realpath(link)
        if os.path.exists(target):  # a link left by a board just pulled points nowhere
            serial_number = _serial_of_by_id_name(link.name)
            seen.append(SerialPortSeen(target, serial_number, link.name, "by-id"))
    return seen


def _seen_by_pyserial() -> list[SerialPortSeen]:
    from serial.tools import list_ports

    return [
        SerialPortSeen(info.device, info.serial_number or "", info.description or "", "pyserial")
        for info in list_ports.comports()
    ]


def serial_ports() -> list[SerialPortSeen]:
    """Every serial port the machine shows, by-id links first (each device once)."""
    seen: dict[str, SerialPortSeen] = {}
    for port in _seen_by_id() + _seen_by_pyserial():
        seen.setdefault(port.device, port)
    return list(seen.values())


def resolve_usb_port(port: str) -> str:
    """The device path now carrying ``usb:SERIAL``; PortLostError when none or several do."""
    serial_number = usb_serial(port)
    devices = sorted({s.device for s in serial_ports() if s.serial_number == serial_number})
    if not devices:
        raise PortLostError(
            f"no serial port has USB serial number {serial_number!r} ({port}): is the board "
            f"plugged in? `tentacle rig ports` lists the ports this machine sees"
        )
    if len(devices) > 1:
        raise PortLostError(
            f"USB serial number {serial_number!r} is on {len(devices)} ports {devices}: two "
            "boards share it; name the port by its path instead"
        )
    return devices[0]
