"""Serial path throughput: 1 kHz x 6 channels for 10 minutes of device time.

Goal (issue 4): zero frames lost without injected faults, and the host side under 20 % of
one core, i.e. under 0.2 s of host CPU per second of device time.

Two transports:

- ``sim://`` in virtual time: SerialRig <-> pyserial URL handler <-> SimFirmware, in one
  process. The firmware runs inside the port's read/write calls, so its CPU is measured
  there (``SimFirmware.cpu_s``, thread CPU time) and subtracted from the process's CPU.
- a pseudo-terminal (``os.openpty``): the firmware runs in its own thread on the master
  side and pyserial opens the slave like a real USB serial device; the device thread's own
  CPU is subtracted.

The benchmark measures the serial path, not the physics: the plant replays one 10 s twin
run of the wave, tiled to the requested length (the twin's speed has its own benchmark).
"""

from __future__ import annotations

import contextlib
import os
import select
import sys
import threading
import time
import tty
from dataclasses import dataclass

import numpy as np
import serial

from benchmarks._table import print_table
from drivers.calibration import LoadCellCalibration, RigCalibration
from drivers.recording import Recording
from drivers.rig import RigSettings, SerialRig
from drivers.sim.firmware import SimFirmware
from drivers.sim.twin import Twin
from drivers.waveform import Waveform

RATE_HZ = 1000.0
FREQ_HZ = 2.0
AMPLITUDE_RAD = 0.25


@dataclass
class _Run:
    t_s: np.ndarray
    commanded_angle_rad: np.ndarray
    servo_angle_rad: np.ndarray
    pressure_counts: np.ndarray
    load_counts: np.ndarray
    truth: object = None


class ReplayPlant:
    """One 10 s twin run of the wave, tiled to any length (whole cycles, so it joins up)."""

    def __init__(self, twin: Twin, seconds: float = 10.0) -> None:
        base = twin.run_waveform(
            Waveform(
                FREQ_HZ, AMPLITUDE_RAD, warmup_cycles=0, measured_cycles=int(seconds * FREQ_HZ)
            ),
            RATE_HZ,
            0,
        )
        self.base = base

    def run_waveform(self, waveform: Waveform, sample_rate_hz: float, trial_index: int) -> _Run:
        n = round(waveform.duration_s * sample_rate_hz)
        idx = np.arange(n) % self.base.t_s.shape[0]
        b = self.base
        return _Run(
            np.arange(n) / sample_rate_hz,
            waveform.angle(np.arange(n) / sample_rate_hz),
            b.servo_angle_rad[idx],
            b.pressure_counts[idx],
            b.load_counts[idx],
        )


def _wave(seconds: float) -> Waveform:
    return Waveform(
        FREQ_HZ, AMPLITUDE_RAD, warmup_cycles=0, measured_cycles=round(seconds * FREQ_HZ)
    )


def _calibration(twin: Twin) -> RigCalibration:
    return RigCalibration(load=LoadCellCalibration(offset_counts=twin.load_offset_counts))


def bench_sim(twin: Twin, plant: ReplayPlant, seconds: float) -> list[object]:
    port = serial.serial_for_url("sim://dragonskin?seed=1", do_not_open=True)
    port.timeout = 0.05
    port.firmware = SimFirmware(plant, twin.calibration)  # the replay plant, not the physics
    port.open()
    rig = SerialRig(port, _calibration(twin), settings=RigSettings(park_after_run=False))
    fw_cpu0 = port.firmware.cpu_s
    cpu0, wall0 = time.process_time(), time.perf_counter()
    rec = rig.run(_wave(seconds))
    cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
    fw_cpu = port.firmware.cpu_s - fw_cpu0
    rig.close()
    return _row("sim:// virtual", seconds, rec, cpu - fw_cpu, fw_cpu, wall)


class PtyDevice(threading.Thread):
    """The firmware on the master side of a pseudo-terminal, as a board on a USB cable."""

    def __init__(self, firmware: SimFirmware, master_fd: int) -> None:
        super().__init__(name="pty-device", daemon=True)
        self.fw, self.fd = firmware, master_fd
        self.stop = threading.Event()
        self.cpu_s = 0.0

    def run(self) -> None:
        cpu0 = time.thread_time()
        pending = b""
        while not self.stop.is_set():
            want_write = [self.fd] if pending else []
            readable, writable, _ = select.select([self.fd], want_write, [], 0.01)
            if readable:
                self.fw.receive(os.read(self.fd, 4096))
            if not pending:
                pending = self.fw.output(4096)
            if pending and (writable or not want_write):
                with contextlib.suppress(BlockingIOError):  # the tty buffer is full: wait
                    pending = pending[os.write(self.fd, pending) :]
        self.cpu_s = time.thread_time() - cpu0


def bench_pty(twin: Twin, plant: ReplayPlant, seconds: float) -> list[object]:
    master, slave = os.openpty()
    tty.setraw(slave)
    os.set_blocking(master, False)
    fw = SimFirmware(plant, twin.calibration)
    device = PtyDevice(fw, master)
    device.start()
    port = serial.Serial(os.ttyname(slave), baudrate=1_000_000, timeout=0.05)
    rig = SerialRig(port, _calibration(twin), settings=RigSettings(park_after_run=False))
    cpu0, wall0 = time.process_time(), time.perf_counter()
    rec = rig.run(_wave(seconds))
    cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
    rig.close()
    device.stop.set()
    device.join()
    os.close(master)
    os.close(slave)
    # The device thread's CPU covers the whole session; the handshake is a negligible part.
    return _row("pty", seconds, rec, cpu - device.cpu_s, device.cpu_s, wall)


def _row(
    name: str, seconds: float, rec: Recording, host_cpu: float, fw_cpu: float, wall: float
) -> list[object]:
    q = rec.quality
    return [
        name,
        f"{seconds:.0f}",
        q.frames_expected,
        q.frames_received,
        q.frames_dropped,
        q.crc_errors,
        f"{host_cpu:.2f}",
        f"{100 * host_cpu / seconds:.2f}",
        f"{fw_cpu:.2f}",
        f"{wall:.1f}",
    ]


def main(argv: list[str] | None = None) -> None:
    args = sys.argv[1:] if argv is None else argv
    sim_s = float(args[0]) if args else 600.0
    pty_s = float(args[1]) if len(args) > 1 else 60.0
    twin = Twin.from_preset("dragonskin", seed=1)
    plant = ReplayPlant(twin)
    rows = [bench_sim(twin, plant, sim_s)]
    if pty_s > 0 and sys.platform.startswith("linux"):
        rows.append(bench_pty(twin, plant, pty_s))
    print_table(
        "Serial path, 1 kHz x 6 channels (31-byte frames); goal: 0 lost, host < 20 % of a core",
        [
            "transport",
            "device s",
            "expected",
            "received",
            "lost",
            "crc err",
            "host CPU s",
            "host %core",
            "fw CPU s",
            "wall s",
        ],
        rows,
    )


if __name__ == "__main__":
    main()
