"""A rig's serial port is opened exclusively: while one process drives the servo over a pty
(the simulated firmware on the master side, as a board on a USB cable), a second process's
SerialRig on the same device is refused with a PortBusyError naming it, before a byte goes
out, and the first keeps its trial."""

from __future__ import annotations

import os
import subprocess
import sys
import tty
from pathlib import Path

import numpy as np
import pytest

from benchmarks.bench_serial import PtyDevice
from drivers.calibration import LoadCellCalibration, RigCalibration
from drivers.rig import SerialRig
from drivers.sim.firmware import SimFirmware
from drivers.sim.twin import Twin
from drivers.waveform import Waveform

REPO = Path(__file__).resolve().parents[2]
SECOND_RIG = """\
import sys
from drivers.errors import PortBusyError
from drivers.rig import SerialRig
try:
    SerialRig(sys.argv[1])
except PortBusyError as exc:
    print(f"refused: {type(exc).__name__}: {exc}", flush=True)
    sys.exit(3)
print("opened", flush=True)
"""

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="needs a Linux pty")


def test_a_second_process_cannot_open_a_port_a_rig_holds() -> None:
    twin = Twin.from_preset("dragonskin", seed=2)
    wave = Waveform(2.0, 0.25, warmup_cycles=0, measured_cycles=1)
    ref = twin.run_waveform(wave, 1000.0, 1)  # also compiles the twin before the rig waits
    master, slave = os.openpty()
    tty.setraw(slave)
    os.set_blocking(master, False)
    path = os.ttyname(slave)
    device = PtyDevice(SimFirmware(twin, twin.calibration), master)
    device.start()
    cal = RigCalibration(load=LoadCellCalibration(offset_counts=twin.load_offset_counts))
    try:
        with SerialRig(path, cal) as rig:  # opened by path: exclusively
            sent_before = device.fw.frames_sent  # the device answers every command
            second = subprocess.run(
                [sys.executable, "-c", SECOND_RIG, path],
                capture_output=True,
                text=True,
                timeout=120,
                env=dict(os.environ, PYTHONPATH=str(REPO)),
            )
            assert second.returncode == 3, second.stdout + second.stderr
            assert f"refused: PortBusyError: cannot open rig port {path!r}: held by another " in (
                second.stdout
            )
            # The device answered nothing more: no frame of the second process reached it
            # (a rig that got through would have sent IDENTIFY, and had its reply).
            assert device.fw.frames_sent == sent_before
            rec = rig.run(wave, trial_index=1)  # the holder's trial is untouched
            assert rec.quality.valid, rec.quality.reasons
            np.testing.assert_array_equal(rec.pressure_counts, ref.pressure_counts)
    finally:
        device.stop.set()
        device.join()
        os.close(master)
        os.close(slave)
