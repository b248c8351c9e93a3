"""The co-simulated board served on its pty, under the device names a lab's programs use.

``simavr://`` starts the co-simulation inside the program that opens it. A lab rehearsing
without hardware wants the board as a separate thing on the bench instead: one process that
runs the compiled firmware under libsimavr (drivers.sim.simavr_process) until it is told to
stop, and a device path any program opens, closes and opens again (``tentacle rig record``,
then ``tentacle label``, then ``tentacle run``, each its own process), as it would
``/dev/ttyACM0``. :func:`serve` makes ``link`` a symlink to the board's pty and, for
``port: usb:SERIAL``, a udev-style ``usb-Tentacle_Rig_SERIAL-if00`` link in a by-id folder
(``TENTACLE_SERIAL_BY_ID`` names it to drivers.usb_port). The harness holds the pty's slave
end open, so a host's close never hangs the line up; the co-simulation paces device time
to the wall clock (libsimavr's pty does not throttle), so the host's timeouts hold.

Control lines on ``control`` (a descriptor: stdin), each answered with one line:
``hang GRAMS`` (a known mass on the load cell, for ``rig calibrate``'s load step; ``hang 0``
takes it off). SIGTERM or SIGINT ends the board within seconds; the links it made are
removed.
"""

from __future__ import annotations

import os
import select
import signal
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import FrameType

from serial.serialutil import SerialException

from drivers.sim.protocol_simavr import CoSimProcess, parse_simavr_options, robot_of_simavr_url

BY_ID_NAME = "usb-Tentacle_Rig_{serial}-if00"
POLL_S = 0.2


@dataclass(frozen=True)
class Served:
    """Where the board is: its pty, and the links made to it."""

    pty: str
    links: tuple[Path, ...]


def by_id_link(folder: Path, serial_number: str) -> Path:
    return folder / BY_ID_NAME.format(serial=serial_number)


def check_link_place(path: Path) -> None:
    """ValueError unless a symlink can go at ``path``: its folder exists, nothing but an
    old symlink is there."""
    if not path.parent.is_dir():
        raise ValueError(f"{path}: folder {path.parent} does not exist")
    if path.exists() and not path.is_symlink():
        raise ValueError(f"{path} exists and is not a symlink: choose another path")


def place_link(path: Path, target: str) -> None:
    """``path`` -> ``target`` in one step (as udev moves a by-id link)."""
    partial = path.with_name(path.name + ".partial")
    partial.unlink(missing_ok=True)
    partial.symlink_to(target)
    partial.replace(path)


def remove_link(path: Path, target: str) -> None:
    """``path`` removed if it is still the link to ``target`` (not another board's since)."""
    if path.is_symlink() and os.readlink(path) == target:
        path.unlink()


class _Stop:
    def __init__(self) -> None:
        self.signal: int | None = None

    def __call__(self, signum: int, frame: FrameType | None) -> None:
        self.signal = signum


def _answer(process: CoSimProcess, line: str) -> str:
    words = line.split()
    if not words:
        return ""
    if words[0] == "hang" and len(words) == 2:
        try:
            head, _ = process.request(f"hang {words[1]}")
        except SerialException as exc:
            return f"ERROR {exc}"
        return head
    return f"ERROR unknown request {words[0]!r}: expected 'hang GRAMS'"


def serve(
    url: str,
    links: list[Path],
    *,
    truth_dir: Path | None = None,
    on_ready: Callable[[Served], None],
    control: int | None = None,
    reply: Callable[[str], None] = print,
) -> int:
    """Serve the board of ``url`` (``simavr://PRESET?...``) until SIGTERM or SIGINT; the
    signal's number. ValueError for a bad URL or link place, SerialException when the
    co-simulation does not start."""
    if not url.startswith("simavr://"):
        raise ValueError(f"{url!r}: only the compiled firmware is served (simavr://PRESET)")
    preset, seed, elf, wiper, events = parse_simavr_options(url)
    for path in links:
        check_link_place(path)
    stop = _Stop()
    previous = {s: signal.signal(s, stop) for s in (signal.SIGTERM, signal.SIGINT)}
    process = CoSimProcess(preset, seed, elf, wiper, events, truth_dir, robot_of_simavr_url(url))
    made: list[Path] = []
    try:
        for path in links:
            place_link(path, process.pty)
            made.append(path)
        on_ready(Served(process.pty, tuple(made)))
        _loop(process, stop, control, reply)
    finally:
        for path in made:
            remove_link(path, process.pty)
        process.stop()
        for s, handler in previous.items():
            signal.signal(s, handler)
    return stop.signal or 0


def _loop(
    process: CoSimProcess, stop: _Stop, control: int | None, reply: Callable[[str], None]
) -> None:
    """Until a signal: the co-simulation watched, control lines (a descriptor) answered."""
    watched = [] if control is None else [control]
    pending = b""
    while stop.signal is None:
        if process.proc.poll() is not None:
            raise SerialException("simavr: the co-simulation process ended")
        ready, _, _ = select.select(watched, [], [], POLL_S)
        if not ready:
            continue
        chunk = os.read(watched[0], 4096)
        if not chunk:
            watched = []  # stdin closed (a background run): serve on until told to stop
            continue
        pending += chunk
        while b"\n" in pending:
            line, pending = pending.split(b"\n", 1)
            answer = _answer(process, line.decode(errors="replace"))
            if answer:
                reply(answer)
