"""The twin's simulated firmware on the far end of a real pty, as a USB serial rig is."""

from __future__ import annotations

import os
import tty
from pathlib import Path

from benchmarks.bench_serial import PtyDevice
from drivers.sim.firmware import SimFirmware
from drivers.sim.twin import Twin


def firmware_on_a_pty(twin: Twin) -> tuple[PtyDevice, int, int]:
    """The firmware of ``twin`` started on a new pty: (its thread, the pty's master end, the
    raw slave end, whose ``os.ttyname`` is the serial port to open)."""
    master, slave = os.openpty()
    tty.setraw(slave)
    os.set_blocking(master, False)
    device = PtyDevice(SimFirmware(twin, twin.calibration), master)
    device.start()
    return device, master, slave


def unplug(device: PtyDevice, master: int) -> None:
    """The device stopped and its end closed: the slave reports hang-up from now on."""
    device.stop.set()
    device.join()
    os.close(master)


class UsbBoard:
    """A board on a USB cable that can be pulled and plugged back under another name.

    Each plug is the twin's firmware on a new pty (so a new /dev/pts/N, as a replug gives a
    new /dev/ttyACMn), and a udev-style ``/dev/serial/by-id`` link in ``by_id`` named
    ``usb-Tentacle_Rig_SERIAL-if00`` pointing at it: the directory ``TENTACLE_SERIAL_BY_ID``
    names. The twin is rebuilt from its preset and seed on each plug (the board rebooted);
    its trial k is a function of (seed, k), so the numbers go on as if never pulled.
    """

    def __init__(self, by_id: Path, serial_number: str, preset: str = "dragonskin", seed: int = 3):
        self.by_id, self.serial_number = by_id, serial_number
        self.preset, self.seed = preset, seed
        self.names: list[str] = []  # every device name the board has had, in order
        self._plugged: tuple[PtyDevice, int, int] | None = None
        by_id.mkdir(parents=True, exist_ok=True)

    @property
    def link(self) -> Path:
        return self.by_id / f"usb-Tentacle_Rig_{self.serial_number}-if00"

    @property
    def port(self) -> str:
        return f"usb:{self.serial_number}"

    def plug(self) -> str:
        """Plug in under a device name the board has not had before; that name."""
        reserved = []  # the kernel reuses a freed pty number: hold those open meanwhile
        while True:
            master, slave = os.openpty()
            if os.ttyname(slave) not in self.names:
                os.close(master)
                os.close(slave)
                break
            reserved.append((master, slave))
        device, master, slave = firmware_on_a_pty(Twin.from_preset(self.preset, seed=self.seed))
        for fds in reserved:
            for fd in fds:
                os.close(fd)
        self._plugged = (device, master, slave)
        name = os.ttyname(slave)
        self.names.append(name)
        partial = self.link.with_name(self.link.name + ".new")
        partial.unlink(missing_ok=True)
        partial.symlink_to(name)
        partial.replace(self.link)  # as udev does: the link moves in one step
        return name

    def unplug(self) -> None:
        if self._plugged is None:
            return
        device, master, slave = self._plugged
        self._plugged = None
        self.link.unlink(missing_ok=True)
        unplug(device, master)
        os.close(slave)

    def frames_sent(self) -> int:
        return 0 if self._plugged is None else self._plugged[0].fw.frames_sent
