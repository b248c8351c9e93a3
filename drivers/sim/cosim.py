"""The compiled firmware under libsimavr: the harness library (firmware/sim/harness.c) via ctypes.

:class:`Harness` loads ``firmware/build/libtentacle-simavr.so``, boots the firmware ELF on a
simulated ATmega328P and exposes one call per millisecond of device time: set the analogue
inputs and the load, run, read the servo pulse back. The UART is a pseudo-terminal whose
slave path is :attr:`Harness.pty`. :func:`ensure_built` runs ``make firmware harness``.
"""

from __future__ import annotations

import ctypes
import shutil
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
BUILD = ROOT / "firmware" / "build"
DEFAULT_ELF = BUILD / "tentacle-rig.elf"
ROBOT_ELF = BUILD / "tentacle-robot.elf"  # three servos and the position channel (A4)
POSITION_CHANNEL = 4  # the robot build's draw-wire sensor: ADC4 (A4)
LIBRARY = BUILD / "libtentacle-simavr.so"
F_CPU = 16_000_000
N_VECTORS = 27
TOOLS = ("avr-gcc", "avr-objcopy", "avr-size", "cc", "make")


class _Stats(ctypes.Structure):
    _fields_ = [
        ("cycles", ctypes.c_uint64),
        ("slept_cycles", ctypes.c_uint64),
        ("uart_out", ctypes.c_uint64),
        ("uart_in", ctypes.c_uint64),
        ("isr_count", ctypes.c_uint64 * N_VECTORS),
        ("isr_cycles", ctypes.c_uint64 * N_VECTORS),
        ("isr_max", ctypes.c_uint32 * N_VECTORS),
        ("pulses", ctypes.c_uint32),
        ("hx_conversions", ctypes.c_uint32),
        ("boots", ctypes.c_uint32),  # starts at the reset vector: 1 unless the device reset
        ("max_kick_gap", ctypes.c_uint32),  # most cycles between two watchdog kicks (WDR)
    ]


class ToolchainMissing(RuntimeError):
    """gcc-avr, avr-libc, libsimavr-dev or libelf-dev is not installed."""


def missing_tools() -> list[str]:
    """The build tools (and libsimavr's header) this machine lacks."""
    missing = [t for t in TOOLS if shutil.which(t) is None]
    if not Path("/usr/include/simavr/sim_avr.h").exists():
        missing.append("libsimavr-dev")
    return missing


def ensure_built() -> None:
    """``make firmware harness`` (a no-op when up to date); ToolchainMissing names what lacks."""
    missing = missing_tools()
    if missing:
        raise ToolchainMissing(
            f"cannot build the firmware and harness: missing {', '.join(missing)} "
            "(run `make system-deps`, see docs/firmware.md)"
        )
    done = subprocess.run(
        ["make", "-s", "-C", str(ROOT / "firmware"), "all", "harness"],
        capture_output=True,
        text=True,
        check=False,
    )
    if done.returncode != 0:
        raise RuntimeError(f"make firmware harness failed:\n{done.stdout}\n{done.stderr}")


class Harness:
    """One simulated ATmega328P running ``elf``; its UART is the pty at :attr:`pty`."""

    def __init__(self, elf: Path | str = DEFAULT_ELF, library: Path | str = LIBRARY) -> None:
        if not Path(elf).is_file():
            raise FileNotFoundError(f"firmware ELF {elf} not found (run `make firmware`)")
        if not Path(library).is_file():
            raise FileNotFoundError(f"harness library {library} not found (run `make harness`)")
        lib = ctypes.CDLL(str(library))
        lib.tsim_init.argtypes = [ctypes.c_char_p]
        lib.tsim_pty.restype = ctypes.c_char_p
        lib.tsim_set_analog_mv.argtypes = [ctypes.c_int, ctypes.c_uint32]
        lib.tsim_add_load.argtypes = [ctypes.c_int32]
        lib.tsim_set_inputs.argtypes = [ctypes.POINTER(ctypes.c_uint32), ctypes.c_int32]
        lib.tsim_pulse_us.restype = ctypes.c_double
        lib.tsim_cycles.restype = ctypes.c_uint64
        lib.tsim_run_us.argtypes = [ctypes.c_uint32]
        lib.tsim_run_us.restype = ctypes.c_uint64
        lib.tsim_stats.argtypes = [ctypes.POINTER(_Stats)]
        lib.tsim_triggers.argtypes = [ctypes.POINTER(ctypes.c_uint64), ctypes.c_uint32]
        lib.tsim_triggers.restype = ctypes.c_uint32
        lib.tsim_snoop.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_size_t]
        lib.tsim_snoop.restype = ctypes.c_size_t
        lib.tsim_set_estop.argtypes = [ctypes.c_int]
        lib.tsim_sync_rises.argtypes = [ctypes.POINTER(ctypes.c_uint64), ctypes.c_uint32]
        lib.tsim_sync_rises.restype = ctypes.c_uint32
        lib.tsim_pulses.argtypes = [
            ctypes.POINTER(ctypes.c_uint64),
            ctypes.POINTER(ctypes.c_double),
            ctypes.c_uint32,
        ]
        lib.tsim_pulses.restype = ctypes.c_uint32
        lib.tsim_servo_us.argtypes = [ctypes.c_int]
        lib.tsim_servo_us.restype = ctypes.c_double
        lib.tsim_servo_pulses.argtypes = [
            ctypes.c_int,
            ctypes.POINTER(ctypes.c_uint64),
            ctypes.POINTER(ctypes.c_double),
            ctypes.c_uint32,
        ]
        lib.tsim_servo_pulses.restype = ctypes.c_uint32
        rc = lib.tsim_init(str(elf).encode())
        if rc != 0:
            raise RuntimeError(f"the harness could not start {elf} (code {rc})")
        self._lib = lib
        self.pty: str = lib.tsim_pty().decode()
        self._snoop = ctypes.create_string_buffer(1 << 16)
        self._mv = (ctypes.c_uint32 * 4)()

    @property
    def cycles(self) -> int:
        return int(self._lib.tsim_cycles())

    @property
    def device_us(self) -> int:
        """Device time since reset, in whole microseconds."""
        return self.cycles // (F_CPU // 1_000_000)

    def set_analog_mv(self, channel: int, millivolts: float) -> None:
        self._lib.tsim_set_analog_mv(channel, max(0, min(5000, round(millivolts))))

    def add_load(self, counts: int) -> None:
        self._lib.tsim_add_load(int(counts))

    def set_inputs(self, millivolts: list[int], load_counts: int) -> None:
        """Channels 0..3 (servo wiper, p1..p3) in millivolts and the load cell's counts."""
        self._mv[:] = list(millivolts)  # ctypes' stubs type the slice as a list of c_uint32 | int
        self._lib.tsim_set_inputs(self._mv, load_counts)

    def run_us(self, us: int) -> int:
        """Run ``us`` of device time; 0 means the host is not reading (nothing was run)."""
        return int(self._lib.tsim_run_us(us))

    @property
    def pulse_us(self) -> float:
        """Width of the last complete servo pulse (0 before the first)."""
        return float(self._lib.tsim_pulse_us())

    def stats(self) -> _Stats:
        s = _Stats()
        self._lib.tsim_stats(ctypes.byref(s))
        return s

    def triggers(self, max_n: int = 8192) -> list[int]:
        """Cycles at which channel 0's conversions started (the sampling instants)."""
        buf = (ctypes.c_uint64 * max_n)()
        n = self._lib.tsim_triggers(buf, max_n)
        return list(buf[:n])

    def snoop(self, direction: int) -> bytes:
        """Wire bytes since the last call: 0 host -> device, 1 device -> host."""
        n = self._lib.tsim_snoop(direction, self._snoop, len(self._snoop))
        return ctypes.string_at(self._snoop, n) if n else b""

    def set_estop(self, closed: bool) -> None:
        """Close (assert) or open the emergency-stop switch on D2."""
        self._lib.tsim_set_estop(1 if closed else 0)

    def sync_rises(self, max_n: int = 8192) -> list[int]:
        """Cycles at which the sync LED (D7) went on, oldest first."""
        buf = (ctypes.c_uint64 * max_n)()
        n = self._lib.tsim_sync_rises(buf, max_n)
        return list(buf[:n])

    def pulses(self, max_n: int = 8192) -> list[tuple[int, float]]:
        """The servo pulses on D9: (rising edge in cycles, width in us), oldest first."""
        rises = (ctypes.c_uint64 * max_n)()
        widths = (ctypes.c_double * max_n)()
        n = self._lib.tsim_pulses(rises, widths, max_n)
        return list(zip(rises[:n], widths[:n], strict=True))

    def servo_us(self, servo: int) -> float:
        """The width of servo ``servo``'s last pulse (0: D9, 1: D10, 2: D11; 0 before any)."""
        return float(self._lib.tsim_servo_us(servo))

    def servo_pulses(self, servo: int, max_n: int = 8192) -> list[tuple[int, float]]:
        """Servo ``servo``'s pulses (0: D9, 1: D10, 2: D11): (rising edge, width in us)."""
        rises = (ctypes.c_uint64 * max_n)()
        widths = (ctypes.c_double * max_n)()
        n = self._lib.tsim_servo_pulses(servo, rises, widths, max_n)
        return list(zip(rises[:n], widths[:n], strict=True))
