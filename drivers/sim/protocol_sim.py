"""pyserial URL handler for ``sim://``: the simulated rig behind a pyserial port.

``serial.serial_for_url("sim://dragonskin?seed=3&drop=0.01")`` opens a port whose far end
is :class:`drivers.sim.firmware.SimFirmware` playing on the twin preset named by the host
part. pyserial finds this module through ``serial.protocol_handler_packages`` (importing
``drivers.sim`` registers it), the way it finds its own ``loop://``.

Query options (all optional):

===================  ========================================================================
``seed``             twin and fault seed (int, default 0)
``garbage``          fraction of the sample stream's bytes corrupted, in [0, 1)
``drop``             fraction of DATA frames dropped, in [0, 1)
``stall_after``      stream seconds until the device falls silent (every time here at most
                     ``1e6`` s) ...
``stall_for``        ... for this many seconds (default 1); the samples in it are lost
``disconnect_after`` stream seconds until the port vanishes (reads and writes raise
                     ``SerialException``; reopening fails) ...
``reconnect_after``  ... until this many wall seconds later it can be reopened (the board has
                     rebooted: parked, clock and sequence from zero). Absent: never.
``realtime``         1 paces device time to the wall clock (the runner then waits settle and
                     rest out); 0 (default) runs it virtually
===================  ========================================================================

Beyond pyserial's API the port offers ``firmware`` (the device object, for tests and
benchmarks to inspect its state) and ``tentacle_truth(tag)``, the twin's ground truth of
the wave started with that tag (the trial index), which the driver attaches to the
Recording as ``truth``. Closing and reopening the same object keeps the device: that is how
the driver reconnects after a disconnection.
"""

from __future__ import annotations

import difflib
import math
import threading
import time
import urllib.parse
from pathlib import Path
from typing import Any

from serial.serialutil import PortNotOpenError, SerialBase, SerialException

from drivers.recording import GroundTruth
from drivers.sim.fault_plan import MAX_FAULT_S, FaultPlan
from drivers.sim.firmware import SimFirmware

_FLOAT_OPTIONS = {
    "garbage": "garbage",
    "drop": "drop",
    "stall_after": "stall_after_s",
    "stall_for": "stall_for_s",
    "disconnect_after": "disconnect_after_s",
    "reconnect_after": "reconnect_after_s",
    "estop_after": "estop_after_s",
    "estop_for": "estop_for_s",
    "jam_after": "jam_after_s",
}
_FRACTIONS = ("garbage", "drop")  # fractions of the stream; the rest are seconds
_POLL_S = 0.002  # how often a blocked read looks at the clock (realtime pacing, stall end)


def twin_url_parts(url: str, scheme: str) -> tuple[str, dict[str, list[str]]]:
    """(preset, query options) of a ``sim://`` or ``simavr://`` URL: the scheme checked and
    the twin preset one the twin has (a near miss suggested); ValueError says what is wrong.
    The part of the URL both simulated ports share; each parses its own options."""
    from drivers.sim.preset_file import is_preset_file, load_preset_file
    from drivers.sim.presets import PRESETS  # parameters only: no physics is loaded

    parts = urllib.parse.urlsplit(url)
    if parts.scheme.lower() != scheme:
        raise ValueError(f"expected a {scheme}:// URL, got {url!r}")
    where = parts.netloc + parts.path if parts.netloc else parts.path
    if is_preset_file(where):
        # sim://my-tentacle.yaml (relative to the working directory), sim:///abs/path.yaml:
        # checked now so that `tentacle check` refuses a bad file; passed on absolute.
        path = Path(urllib.parse.unquote(where)).resolve()
        try:
            load_preset_file(path)
        except ValueError as exc:
            raise ValueError(f"{scheme} URL {url!r}: {exc}") from None
        return str(path), urllib.parse.parse_qs(parts.query, keep_blank_values=True)
    preset = (parts.netloc or parts.path.strip("/")).lower()
    if not preset:
        raise ValueError(f"{scheme} URL {url!r} names no twin preset (e.g. {scheme}://dragonskin)")
    if preset not in PRESETS:
        raise ValueError(
            f"{scheme} URL {url!r}: no twin preset {preset!r}{_suggest(preset, PRESETS)} "
            f"(presets: {', '.join(sorted(PRESETS))})"
        )
    return preset, urllib.parse.parse_qs(parts.query, keep_blank_values=True)


def seed_option(text: str) -> int:
    """A URL's ``seed=`` value: a whole number >= 0 (ValueError says so)."""
    try:
        seed = int(text)
    except ValueError:
        raise ValueError("must be a whole number >= 0") from None
    if seed < 0:
        raise ValueError("must be a whole number >= 0")
    return seed


ROBOT_CONFIGURATIONS = ("static", "free")  # drivers/sim/robot.py's (no physics imported)


def robot_of_sim_url(url: str) -> str | None:
    """``robot=static|free`` of a ``sim://`` URL: the three-tentacle robot on the preset's
    tentacles (drivers/sim/robot.py) instead of the tank; None for the tank."""
    values = twin_url_parts(url, "sim")[1].get("robot")
    return values[-1] if values else None


def parse_sim_url(url: str) -> tuple[str, FaultPlan, bool]:
    """(preset, faults, realtime) from a ``sim://`` URL; ValueError names a bad option.

    The one parser of these URLs: the port uses it when it opens, and the campaign file's
    validation (``tentacle check``) uses it too, so a URL that passes ``check`` opens.
    """
    preset, options = twin_url_parts(url, "sim")
    kwargs: dict[str, Any] = {}
    realtime = False
    for key, values in options.items():
        value = values[-1]
        try:
            if len(values) > 1:
                raise ValueError(f"given {len(values)} times")
            if key == "seed":
                kwargs["seed"] = seed_option(value)
            elif key == "realtime":
                if value not in ("0", "1"):
                    raise ValueError("must be 0 or 1")
                realtime = value == "1"
            elif key == "robot":
                if value not in ROBOT_CONFIGURATIONS:
                    raise ValueError(f"must be one of {', '.join(ROBOT_CONFIGURATIONS)}")
            elif key in _FLOAT_OPTIONS:
                kwargs[_FLOAT_OPTIONS[key]] = _number(key, value)
            else:
                known = ["seed", "realtime", "robot", *_FLOAT_OPTIONS]
                raise ValueError(
                    f"unknown option{_suggest(key, known)} (known: {', '.join(known)})"
                )
        except ValueError as exc:
            raise ValueError(f"sim URL option {key}={value!r}: {exc}") from None
    try:
        faults = FaultPlan(**kwargs)
    except ValueError as exc:
        raise ValueError(f"sim URL {url!r}: {exc}") from None
    return preset, faults, realtime


def _number(key: str, text: str) -> float:
    try:
        number = float(text)
    except ValueError:
        raise ValueError("must be a number") from None
    if not math.isfinite(number):
        raise ValueError("must be finite")
    if key in _FRACTIONS and not 0.0 <= number < 1.0:
        raise ValueError("must be a fraction in [0, 1)")
    if number < 0:
        raise ValueError("must be >= 0 (seconds)")
    if number > MAX_FAULT_S:
        raise ValueError(f"must be at most {MAX_FAULT_S:g} (seconds)")
    return number


def _suggest(word: str, known: Any) -> str:
    hint = difflib.get_close_matches(word, list(known), n=1, cutoff=0.6)
    return f"; did you mean {hint[0]!r}?" if hint else ""


class Serial(SerialBase):
    """A pyserial port whose other end is the simulated firmware."""

    is_open: bool  # set by pyserial, which has no type hints

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.firmware: SimFirmware | None = None
        self._cond = threading.Condition()
        super().__init__(*args, **kwargs)

    # ---- open / close -----------------------------------------------------------------

    def open(self) -> None:
        if self.is_open:
            raise SerialException("Port is already open.")
        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        with self._cond:
            if self.firmware is None:
                self.firmware = self._make_firmware(str(self._port))
            elif not self.firmware.try_reconnect():
                raise SerialException(f"could not open port {self._port}: no such device")
            self.is_open = True

    @staticmethod
    def _make_firmware(url: str) -> SimFirmware:
        preset, faults, realtime = parse_sim_url(url)
        from drivers.sim.twin import Twin  # the physics loads only when a port opens

        robot = robot_of_sim_url(url)
        if robot is not None:
            from drivers.sim.robot import RobotParams, RobotTwin
            from drivers.sim.robot_plant import RobotPlant

            twin = RobotTwin(RobotParams(material=preset), seed=faults.seed)
            return SimFirmware(RobotPlant(twin, robot), faults=faults, realtime=realtime)
        return SimFirmware(
            Twin.from_preset(preset, seed=faults.seed), faults=faults, realtime=realtime
        )

    def close(self) -> None:
        with self._cond:
            self.is_open = False
            self._cond.notify_all()

    def _reconfigure_port(self, *args: Any, **kwargs: Any) -> None:
        """Nothing to configure: baud rate and framing do not exist on this link."""

    # ---- data -------------------------------------------------------------------------

    def _check(self) -> SimFirmware:
        if not self.is_open or self.firmware is None:
            raise PortNotOpenError()
        if self.firmware.disconnected:
            raise SerialException("sim: device disconnected (the USB device went away)")
        return self.firmware

    @property
    def in_waiting(self) -> int:
        with self._cond:
            return self._check().pending()

    def read(self, size: int = 1) -> bytes:
        deadline = None if self._timeout is None else time.monotonic() + self._timeout
        out = bytearray()
        with self._cond:
            while len(out) < size:
                fw = self._check()
                out += fw.output(size - len(out))
                if out:
                    break  # return what is there, as a real port does once bytes arrived
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0:
                    break
                self._cond.wait(_POLL_S if remaining is None else min(_POLL_S, remaining))
        return bytes(out)

    def write(self, data: bytes | bytearray | memoryview) -> int:
        with self._cond:
            fw = self._check()
            fw.receive(bytes(data))
            self._cond.notify_all()
        return len(data)

    def reset_input_buffer(self) -> None:
        with self._cond:
            fw = self._check()
            fw.discard_output()

    def reset_output_buffer(self) -> None:
        self._check()

    def cancel_read(self) -> None:
        with self._cond:
            self._cond.notify_all()

    # ---- the twin's truth -------------------------------------------------------------

    def tentacle_truth(self, tag: int) -> GroundTruth | None:
        """Ground truth of the wave started with ``tag``, or None if there was none."""
        fw = self.firmware
        return None if fw is None else fw.truths.get(tag)

    # ---- modem lines (none on this link) -------------------------------------------

    def _update_rts_state(self) -> None:
        pass

    def _update_dtr_state(self) -> None:
        pass

    def _update_break_state(self) -> None:
        pass

    @property
    def cts(self) -> bool:
        return True

    @property
    def dsr(self) -> bool:
        return True

    @property
    def ri(self) -> bool:
        return False

    @property
    def cd(self) -> bool:
        return True
