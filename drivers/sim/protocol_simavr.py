"""pyserial URL handler for ``simavr://``: the compiled firmware, co-simulated on the twin.

``serial.serial_for_url("simavr://dragonskin?seed=1")`` starts ``drivers.sim.simavr_process``
(the firmware ELF on libsimavr, the plant on the twin preset named by the host part, in a
process of its own) and opens the pseudo-terminal its UART is wired to with pyserial's
POSIX backend: the bytes the driver reads are the machine code's. pyserial finds this
module through ``serial.protocol_handler_packages``, as it finds ``sim://``.

Query options: ``seed`` (twin seed, default 0), ``elf`` (the firmware, default
``firmware/build/tentacle-rig.elf``; build it with ``make firmware harness``), ``robot``
(``static`` or ``free``: the firmware's robot build, ``tentacle-robot.elf`` by default, on
the three-tentacle robot's plant, drivers.sim.robot_cosim),
``wiper=0`` (a servo without the potentiometer modification: the wiper input reads 0 V),
and protocol v2's scripted inputs, in device seconds from the first wave's sample 0:
``estop_after`` (the e-stop switch closes; at least 0.05 s, the wire is read every 20 ms),
``estop_for`` (and opens again so long after, default 1) and ``jam_after`` (the servo jams
where it is, for good).

Beyond pyserial's API the port offers ``tentacle_truth(tag)`` (the twin's ground truth of
the wave started with that tag, from the motion the plant actually played), ``probe()``
(the device's cycle counters, servo pulse and sampling instants) and ``shutdown()``.
Closing and reopening keeps the simulated board running, as a real one would.
"""

from __future__ import annotations

import io
import json
import math
import os
import select
import subprocess
import sys
import threading
import time
import weakref
from pathlib import Path
from typing import Any

import numpy as np
from serial.serialposix import Serial as PosixSerial
from serial.serialutil import SerialException

from drivers.recording import GroundTruth
from drivers.sim.cosim import DEFAULT_ELF, LIBRARY, ROBOT_ELF, ROOT
from drivers.waveform import SHAPES, Waveform

ROBOT_CONFIGURATIONS = ("static", "free")  # drivers/sim/robot.py's (no physics imported)

START_TIMEOUT_S = 120.0  # first start imports numpy/scipy/numba and loads the JIT cache
REPLY_TIMEOUT_S = 30.0


_EVENT_OPTIONS = ("estop_after", "estop_for", "jam_after")


def parse_simavr_url(url: str) -> tuple[str, int, Path, bool]:
    """(preset, seed, elf, wiper) from a ``simavr://`` URL; ValueError names a bad option."""
    preset, seed, elf, wiper, _ = parse_simavr_options(url)
    return preset, seed, elf, wiper


def parse_simavr_options(url: str) -> tuple[str, int, Path, bool, dict[str, float]]:
    """:func:`parse_simavr_url` and the scripted inputs (``estop_after`` ...; seconds)."""
    from drivers.sim.protocol_sim import seed_option, twin_url_parts

    preset, options = twin_url_parts(url, "simavr")
    seed, elf, wiper = 0, ROBOT_ELF if robot_of_simavr_url(url) else DEFAULT_ELF, True
    events: dict[str, float] = {}
    for key, values in options.items():
        value = values[-1]
        try:
            if len(values) > 1:
                raise ValueError(f"given {len(values)} times")
            if key == "seed":
                seed = seed_option(value)
            elif key == "elf":
                elf = Path(value)
            elif key == "wiper":
                if value not in ("0", "1"):
                    raise ValueError("must be 0 or 1")
                wiper = value == "1"
            elif key in _EVENT_OPTIONS:
                events[key] = _seconds(value)
            elif key == "robot":
                if value not in ROBOT_CONFIGURATIONS:
                    raise ValueError(f"must be one of {', '.join(ROBOT_CONFIGURATIONS)}")
            else:
                known = ", ".join(("seed", "elf", "wiper", "robot", *_EVENT_OPTIONS))
                raise ValueError(f"unknown option (known: {known})")
        except ValueError as exc:
            raise ValueError(f"simavr URL option {key}={value!r}: {exc}") from None
    return preset, seed, elf, wiper, events


def robot_of_simavr_url(url: str) -> str | None:
    """``robot=static|free`` of a ``simavr://`` URL: the firmware's robot build
    (``firmware/build/tentacle-robot.elf`` unless ``elf=`` says otherwise) on the robot's
    plant (drivers.sim.robot_cosim); None for the tank."""
    from drivers.sim.protocol_sim import twin_url_parts

    values = twin_url_parts(url, "simavr")[1].get("robot")
    return values[-1] if values else None


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ValueError("must be a number of seconds") from None
    if not (math.isfinite(value) and 0.0 <= value <= 1e6):
        raise ValueError("must be in [0, 1e6] seconds")
    return value


class _Process:
    """The co-simulation process and its control pipe (stdin requests, stdout replies)."""

    def __init__(
        self,
        preset: str,
        seed: int,
        elf: Path,
        wiper: bool,
        events: dict[str, float],
        truth_dir: Path | None = None,
        robot: str | None = None,
    ) -> None:
        for path, make in ((elf, "make firmware"), (LIBRARY, "make harness")):
            if not path.is_file():
                raise SerialException(f"simavr: {path} is missing (run `{make}`)")
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
        cmd = [sys.executable, "-m", "drivers.sim.simavr_process"]
        cmd += ["--preset", preset, "--seed", str(seed), "--elf", str(elf)]
        cmd += [] if wiper else ["--no-wiper"]
        for key, value in events.items():
            cmd += [f"--{key.replace('_', '-')}", repr(value)]
        cmd += [] if truth_dir is None else ["--truth-dir", str(truth_dir)]
        cmd += [] if robot is None else ["--robot", robot]
        self.proc = subprocess.Popen(
            cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env, bufsize=0
        )
        self.lock = threading.Lock()
        line = self._line(START_TIMEOUT_S)
        if not line.startswith("/"):
            self.stop()
            raise SerialException(f"simavr: the co-simulation did not start: {line or 'no reply'}")
        self.pty = line

    def _line(self, timeout: float) -> str:
        out = self.proc.stdout
        assert out is not None
        deadline = time.monotonic() + timeout
        buf = b""
        while not buf.endswith(b"\n"):
            left = deadline - time.monotonic()
            ready, _, _ = select.select([out], [], [], max(left, 0))
            if not ready:
                raise SerialException("simavr: the co-simulation stopped answering")
            byte = out.read(1)
            if not byte:
                raise SerialException("simavr: the co-simulation process ended")
            buf += byte
        return buf.decode().strip()

    def _exactly(self, n: int) -> bytes:
        out = self.proc.stdout
        assert out is not None
        chunks, got = [], 0
        while got < n:
            chunk = out.read(n - got)
            if not chunk:
                raise SerialException("simavr: the co-simulation process ended mid-reply")
            chunks.append(chunk)
            got += len(chunk)
        return b"".join(chunks)

    def request(self, line: str) -> tuple[str, bytes]:
        with self.lock:
            assert self.proc.stdin is not None and self.proc.stdout is not None
            self.proc.stdin.write(line.encode() + b"\n")
            self.proc.stdin.flush()
            head = self._line(REPLY_TIMEOUT_S)
            if head.startswith("TRUTH "):
                return head, self._exactly(int(head.split()[1]))
            if head == "PROBE":
                return head, self._line(REPLY_TIMEOUT_S).encode()
            if head.startswith(("HUNG ", "PLACED ")):
                return head, b""
            raise SerialException(f"simavr: unexpected reply {head!r}")

    def stop(self) -> None:
        _stop(self.proc)


CoSimProcess = _Process  # for drivers.sim.served_board, which serves the pty to others


def _stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is not None:
        return
    try:
        if proc.stdin is not None:
            proc.stdin.close()  # end of stdin ends the loop
        proc.wait(timeout=5)
    except (OSError, subprocess.TimeoutExpired):
        proc.kill()
        proc.wait(timeout=5)


class Serial(PosixSerial):
    """A POSIX serial port on the co-simulated board's pty."""

    portstr: str | None  # set by pyserial, which has no type hints

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self._sim: _Process | None = None
        self._url: str | None = None
        self._preset = ""
        self._seed = 0
        self._twin: Any = None
        self._robot: str | None = None
        super().__init__(*args, **kwargs)

    def open(self) -> None:
        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        if self._sim is None:
            self._url = str(self._port)
            try:
                self._preset, self._seed, elf, wiper, events = parse_simavr_options(self._url)
            except ValueError as exc:
                raise SerialException(str(exc)) from None
            robot = robot_of_simavr_url(self._url)
            self._sim = _Process(self._preset, self._seed, elf, wiper, events, None, robot)
            self._robot = robot
            weakref.finalize(self, _stop, self._sim.proc)
        elif self._sim.proc.poll() is not None:
            raise SerialException("simavr: the co-simulation process has ended")
        url_name = self.portstr
        self.portstr = self._sim.pty
        try:
            super().open()
        finally:
            self.portstr = url_name

    def shutdown(self) -> None:
        """Close the port and end the co-simulation."""
        self.close()
        if self._sim is not None:
            self._sim.stop()

    def probe(self) -> dict[str, Any]:
        """The harness's counters: cycles, sleep, interrupts, servo pulse, sampling instants."""
        if self._sim is None:
            raise SerialException("simavr: not started")
        _, data = self._sim.request("probe")
        return dict(json.loads(data))

    def place_robot(self, metres: float) -> None:
        """The robot's body moved to ``metres`` from where the wave began, at rest (the
        robot build only): a known position for its position channel."""
        if self._sim is None:
            raise SerialException("simavr: not started")
        self._sim.request(f"place {float(metres)!r}")

    def tentacle_truth(self, tag: int) -> GroundTruth | None:
        """The twin's ground truth of the wave started with ``tag`` (None if there was none)."""
        if self._sim is None:
            return None
        _, blob = self._sim.request(f"truth {int(tag)}")
        if not blob:
            return None
        if self._twin is None:
            from drivers.sim.robot import RobotParams, RobotTwin
            from drivers.sim.twin import Twin

            if self._robot is None:
                self._twin = Twin.from_preset(self._preset, seed=self._seed)
            else:  # the sensorised tentacle on the robot's servo
                self._twin = RobotTwin(RobotParams(material=self._preset), self._seed).twin
        return truth_from_blob(self._twin, blob)


def wave_of_blob(blob: bytes) -> Waveform:
    """The wave a truth blob (``truth TAG``'s reply, or a ``--truth-dir`` file) was played for."""
    with np.load(io.BytesIO(blob), allow_pickle=False) as z:
        f, a, offset, warmup, measured, shape, rise = z["wave"].tolist()
    rise = rise if SHAPES[int(shape)] == "asymmetric" else 0.5
    return Waveform(f, a, offset, int(warmup), int(measured), SHAPES[int(shape)], rise)


def truth_from_blob(twin: Any, blob: bytes) -> GroundTruth | None:
    """The ground truth of a truth blob, by ``twin`` (the co-simulation's own preset and
    seed); None when the wave was too short to hold one."""
    with np.load(io.BytesIO(blob), allow_pickle=False) as z:
        t, servo, phi, thrust = (z[k] for k in ("t_s", "servo", "phi", "thrust"))
    if t.size < 4:
        return None
    return twin.ground_truth(t, servo, phi, thrust, wave_of_blob(blob))  # type: ignore[no-any-return]
