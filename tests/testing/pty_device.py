"""The twin's simulated firmware on the far end of a real pty, as a USB serial rig is."""

from __future__ import annotations

import os
import tty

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
