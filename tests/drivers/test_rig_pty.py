"""The real-serial path: pyserial's POSIX backend on a pseudo-terminal, firmware on the far end.

The simulated firmware runs in its own thread on the pty's master side, as a board on a USB
cable would; the driver opens the slave by its /dev/pts path like any serial device. The
samples must be the twin's, and a vanished device (the master closed) must surface as a
lost port, not as numbers.
"""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest
import serial

from drivers.calibration import LoadCellCalibration, RigCalibration
from drivers.errors import PortLostError
from drivers.rig import RigSettings, SerialRig
from drivers.sim.twin import Twin
from drivers.waveform import Waveform
from tests.testing.pty_device import firmware_on_a_pty, unplug

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="needs a Linux pty")


@pytest.mark.slow  # about 6 s alone, most of it the twin's first JIT compile
def test_trial_over_a_pty_is_the_twin_sample_for_sample() -> None:
    twin = Twin.from_preset("dragonskin", seed=2)
    wave = Waveform(2.0, 0.25, warmup_cycles=0, measured_cycles=2)
    ref = twin.run_waveform(wave, 1000.0, 3)
    device, master, slave = firmware_on_a_pty(twin)
    cal = RigCalibration(load=LoadCellCalibration(offset_counts=twin.load_offset_counts))
    try:
        port = serial.Serial(os.ttyname(slave), baudrate=1_000_000, timeout=0.05)
        # A patient link: what is tested is the samples, not how fast a loaded machine answers.
        with SerialRig(port, cal, settings=RigSettings(command_timeout_s=2.0)) as rig:
            rec = rig.run(wave, trial_index=3)
            assert device.fw.state.name == "PARKED"
    finally:
        unplug(device, master)
        os.close(slave)
    assert rec.quality.valid, rec.quality.reasons
    assert rec.quality.frames_received == 1000
    np.testing.assert_array_equal(rec.pressure_counts, ref.pressure_counts)
    np.testing.assert_array_equal(rec.load_counts, ref.load_counts)


def test_a_pty_that_goes_away_is_a_lost_port() -> None:
    twin = Twin.from_preset("dragonskin", seed=2)
    device, master, slave = firmware_on_a_pty(twin)
    port = serial.Serial(os.ttyname(slave), baudrate=1_000_000, timeout=0.05)
    rig = SerialRig(port, settings=RigSettings(reconnect_budget_s=0.3, command_timeout_s=0.1))
    unplug(device, master)  # the "USB device" is gone: the slave reports hang-up
    try:
        with pytest.raises((PortLostError,)):
            for _ in range(20):  # the loss shows on the next read; give the reader a moment
                rig.status()
    finally:
        rig.close()
        os.close(slave)
