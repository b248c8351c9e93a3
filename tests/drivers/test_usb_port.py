"""A rig named by its USB serial number (``port: usb:SERIAL``) is found wherever it is plugged.

The truth is the filesystem as udev leaves it: ``/dev/serial/by-id`` links to real serial
devices (pseudo-terminals here, with the twin's firmware on the far end), moved when the
board is plugged in again under another name. The samples after the replug are the twin's
own (its trial k is a function of seed and k), so nothing is lost or invented by the move.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest

from drivers.calibration import LoadCellCalibration, RigCalibration
from drivers.errors import PortLostError
from drivers.rig import RigSettings, SerialRig
from drivers.sim.twin import Twin
from drivers.usb_port import BY_ID_ENV, resolve_usb_port, usb_serial
from drivers.waveform import Waveform
from tests.testing.pty_device import UsbBoard

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="needs a Linux pty")


@pytest.fixture
def by_id(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    folder = tmp_path / "by-id"
    monkeypatch.setenv(BY_ID_ENV, str(folder))
    return folder


def test_the_serial_number_finds_the_device_and_follows_a_rename(by_id: Path) -> None:
    board = UsbBoard(by_id, "A10K7QX2")
    try:
        first = board.plug()
        assert resolve_usb_port("usb:A10K7QX2") == first
        board.unplug()
        with pytest.raises(PortLostError, match="A10K7QX2"):
            resolve_usb_port("usb:A10K7QX2")  # pulled: nothing carries it
        second = board.plug()
        assert second != first and resolve_usb_port("usb:A10K7QX2") == second
    finally:
        board.unplug()


def test_two_boards_with_one_serial_number_are_refused_by_name(by_id: Path) -> None:
    one, two = UsbBoard(by_id, "SAME1"), UsbBoard(by_id, "SAME1")
    two_link = by_id / "usb-Other_Board_SAME1-if00"
    try:
        one.plug()
        name = two.plug()  # overwrote one's link: give it a link of its own, as udev would
        one.plug()
        two_link.symlink_to(name)
        with pytest.raises(PortLostError, match="2 ports"):
            resolve_usb_port("usb:SAME1")
    finally:
        two_link.unlink(missing_ok=True)
        one.unplug()
        two.unplug()


@pytest.mark.parametrize("bad", ["usb:", "usb:../ttyACM0", "usb:a/b"])
def test_a_malformed_usb_port_says_what_to_write(bad: str) -> None:
    with pytest.raises(ValueError, match="usb:SERIAL"):
        usb_serial(bad)


def test_a_replug_under_another_name_is_followed_and_the_samples_are_the_twins(
    by_id: Path,
) -> None:
    board = UsbBoard(by_id, "RIG42")
    twin = Twin.from_preset("dragonskin", seed=3)
    wave = Waveform(2.0, 0.25, warmup_cycles=0, measured_cycles=1)
    cal = RigCalibration(load=LoadCellCalibration(offset_counts=twin.load_offset_counts))
    settings = RigSettings(command_timeout_s=2.0, reconnect_budget_s=10.0)
    first = board.plug()
    try:
        with SerialRig(board.port, cal, settings=settings) as rig:
            assert rig.source == "usb:RIG42"
            before = rig.run(wave, trial_index=1)
            board.unplug()
            second = board.plug()
            assert second != first
            after = rig.run(wave, trial_index=2)
            assert rig.reconnects == 1
    finally:
        board.unplug()
    for index, rec in ((1, before), (2, after)):
        assert rec.quality.valid, rec.quality.reasons
        want = Twin.from_preset("dragonskin", seed=3).run_waveform(wave, 1000.0, index)
        np.testing.assert_array_equal(rec.pressure_counts, want.pressure_counts)
    assert not os.path.exists(board.link)
