"""The co-simulation process behind ``simavr://``: firmware on libsimavr, plant on the twin.

``python -m drivers.sim.simavr_process --preset dragonskin --seed 1 [--elf PATH]`` boots the
firmware ELF in the harness (drivers.sim.cosim), prints the pty's path on its first line of
stdout and then runs, one millisecond of device time per tick:

1. the servo goal is the width of the last complete pulse on D9 (1500 us neutral,
   1000 us per 90 degrees), held by the plant for the tick;
2. the plant (drivers.sim.plant) gives the pins' values at the tick's start: the wiper and
   the three pressure sensors' voltages, latched by the ADC when a conversion starts, and
   the load cell's counts, averaged by the HX711 model over each 12.5 ms conversion;
3. the device runs the tick; the wire's bytes are parsed to know which wave (tag, t0,
   samples) the host started, so that the twin's truth of that wave can be cut out.

Pacing: device time never runs ahead of the wall clock; when the machine is too busy to
keep up, device time falls behind it, at most 50 ms are made up at a time, and no byte is
lost (the harness stops the device while the host does not read). The host's timeouts are
wall-clock ones, generous for a device running a little slower than real time.

Control on stdin, one line each, answered on stdout: ``truth TAG`` (``TRUTH n`` and n bytes
of an .npz: the twin's motion over the wave, or n = 0), ``probe`` (``PROBE`` and a JSON line
of the device's counters), ``hang GRAMS`` (``HUNG n``: a known mass hung on the load cell,
n counts added to its reading; ``hang 0`` takes it off), ``place METRES`` (``PLACED``: the
robot's body moved there from where the wave began, at rest). ``--robot free|static`` runs
the robot build's plant instead (drivers.sim.robot_cosim: three tentacles, each on its own
servo pin, D9, D10, D11, and the body's position on A4). ``--truth-dir DIR`` also writes
each finished wave's truth there (``NNNN-tagT.npz``, the blob ``truth`` answers), for a
host that reaches the board through its pty alone (``tentacle sim serve``). End of stdin
ends the process.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import os
import select
import sys
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np
from scipy.constants import g as STANDARD_GRAVITY

from drivers import protocol as p
from drivers.sim.cosim import DEFAULT_ELF, F_CPU, POSITION_CHANNEL, Harness
from drivers.sim.plant import TICK_S, PinValues, SteppedPlant, adc_volts
from drivers.sim.robot import RobotParams, RobotTwin
from drivers.sim.robot_cosim import SteppedRobot, goals_of_widths, position_millivolts
from drivers.sim.twin import Twin

TICK_US = round(TICK_S * 1e6)
MAX_LAG_S = 0.05  # behind the wall clock by more than this, the rest is not made up
SERVO_CENTER_US = 1500.0
SERVO_US_PER_RAD = 1000.0 / (math.pi / 2)
KEEP_WAVES = 8
BOOT_TICKS = 20  # device time run before the pty is announced (bytes before RXEN are lost)
SNOOP_TICKS = 20  # the wire is parsed every 20 ms, and before a truth is answered


@dataclass
class WaveSpan:
    start: p.WaveStart
    t0_us: int
    samples: int
    rate_hz: int
    done: bool = False


class WireWatcher:
    """Which waves the host started and the device acknowledged, from the wire's bytes."""

    def __init__(self) -> None:
        self.host = p.FrameParser()
        self.device = p.FrameParser()
        self.starts: dict[int, p.WaveStart] = {}
        self.rates: dict[int, int] = {}
        self.rate_hz = 1000
        self.current: WaveSpan | None = None
        self.finished: deque[WaveSpan] = deque()
        self.parks = 0  # PARK commands the host sent (the robot is put back: robot_cosim)

    def feed(self, host: bytes, device: bytes) -> None:
        for f in self.host.feed(host):
            if f.type == p.Msg.START_WAVE and len(f.payload) == p.START_WAVE_STRUCT.size:
                self.starts[f.seq] = p.unpack_wave_start(f.payload)
            elif f.type == p.Msg.SET_RATE and len(f.payload) == p.RATE_STRUCT.size:
                self.rates[f.seq] = p.RATE_STRUCT.unpack(f.payload)[0]
            elif f.type == p.Msg.PARK:
                self.parks += 1
        if not device:
            return
        for f in self.device.feed(device):
            if f.type == p.Msg.ACK:
                cmd, seq, data = p.unpack_ack(f.payload)
                if cmd == p.Msg.SET_RATE and seq in self.rates:
                    self.rate_hz = self.rates.pop(seq)
                elif cmd == p.Msg.START_WAVE and seq in self.starts:
                    t0, n = p.START_ACK_STRUCT.unpack(data)
                    self.current = WaveSpan(self.starts.pop(seq), t0, n, self.rate_hz)
            elif f.type == p.Msg.WAVE_DONE and self.current is not None:
                self.current.done = True
                self.finished.append(self.current)
                self.current = None
                while len(self.finished) > KEEP_WAVES:
                    self.finished.popleft()


class History:
    """The plant's motion per tick: device time, servo angle, chain state, thrust."""

    def __init__(self) -> None:
        self.t_us: list[int] = []
        self.servo: list[float] = []
        self.phi: list[np.ndarray] = []
        self.thrust: list[float] = []

    def add(self, t_us: int, servo: float, phi: np.ndarray, thrust: float) -> None:
        self.t_us.append(t_us)
        self.servo.append(servo)
        self.phi.append(phi)
        self.thrust.append(thrust)

    def trim_before(self, t_us: int) -> None:
        i = 0
        while i < len(self.t_us) and self.t_us[i] < t_us:
            i += 1
        if i:
            for seq in (self.t_us, self.servo, self.phi, self.thrust):
                del seq[:i]

    def cut(self, span: WaveSpan) -> bytes:
        """The motion over ``span`` as an .npz (times from the wave's sample 0)."""
        t = np.asarray(self.t_us, dtype=np.int64)
        end = span.t0_us + round(span.samples * 1e6 / span.rate_hz)
        sel = np.flatnonzero((t >= span.t0_us) & (t < end))
        s = span.start
        buf = io.BytesIO()
        np.savez(
            buf,
            t_s=(t[sel] - span.t0_us) / 1e6,
            servo=np.asarray(self.servo)[sel],
            phi=np.stack([self.phi[i] for i in sel]) if sel.size else np.zeros((0, 0)),
            thrust=np.asarray(self.thrust)[sel],
            wave=np.array(
                [
                    *(s.frequency_hz, s.amplitude_rad, s.offset_rad),
                    *(s.warmup_cycles, s.measured_cycles, s.shape, s.rise_fraction),
                ]
            ),
        )
        return buf.getvalue()


@dataclass(frozen=True)
class Events:
    """Scripted inputs, device seconds from the first wave's sample 0 (None: never)."""

    estop_after: float | None = None  # the e-stop switch closes
    estop_for: float = 1.0  # and opens again
    jam_after: float | None = None  # the servo jams where it is

    def due(self, first_t0: int | None, now_us: int) -> tuple[bool, bool]:
        """(the e-stop switch closed, the servo jammed) at device time ``now_us``."""
        if first_t0 is None:
            return False, False
        since = ((now_us - first_t0) & 0xFFFFFFFF) / 1e6
        e = self.estop_after
        estop = e is not None and e <= since < e + self.estop_for
        return estop, self.jam_after is not None and since >= self.jam_after


class CoSimulation:
    def __init__(
        self,
        preset: str,
        seed: int,
        elf: str,
        wiper: bool = True,
        events: Events | None = None,
        truth_dir: Path | None = None,
        robot: str | None = None,
    ) -> None:
        self.truth_dir = truth_dir  # each finished wave's truth written there too
        self.truths_written = 0
        self.hung_counts = 0  # a known mass on the load cell (``hang GRAMS``)
        self.wiper = wiper  # False: no potentiometer wired, the pull-down holds A0 at 0 V
        self.events = events or Events()
        self.first_t0: int | None = None  # sample 0 of the first wave (device us)
        self.jam_rad: float | None = None  # where the servo jammed
        self.harness = Harness(elf)
        self.robot: SteppedRobot | None = None  # the robot build's plant (robot_cosim.py)
        self.robot_t0: int | None = None  # sample 0 of the wave the robot's body swims
        self.robot_parks = 0  # the PARKs the robot was put back for
        if robot is None:
            self.twin = Twin.from_preset(preset, seed=seed)
            SteppedPlant(self.twin).step(0.0)  # compile the kernels before the clock starts
            self.plant = SteppedPlant(self.twin)
        else:
            robot_twin = RobotTwin(RobotParams(material=preset), seed=seed)
            self.twin = robot_twin.twin
            SteppedRobot(robot_twin, robot).step([0.0] * 3)  # the kernels compiled first
            self.robot = SteppedRobot(robot_twin, robot)
            self.plant = self.robot.sensed
        self.watch = WireWatcher()
        self.history = History()
        self.truths: dict[int, bytes] = {}
        self.wall_lag_s = 0.0
        self.ticks = 0

    def goal_rad(self) -> float:
        if self.jam_rad is not None:  # a jammed servo: its goal is where it stuck
            return self.jam_rad
        width = self.harness.pulse_us
        return 0.0 if width <= 0 else (width - SERVO_CENTER_US) / SERVO_US_PER_RAD

    def _scripted_inputs(self, t_us: int) -> None:
        if self.first_t0 is None and self.watch.current is not None:
            self.first_t0 = self.watch.current.t0_us
        estop, jam = self.events.due(self.first_t0, t_us)
        self.harness.set_estop(estop)
        if jam and self.jam_rad is None:
            self.jam_rad = float(self.plant.theta)

    def tick(self) -> bool:
        """One millisecond of device time; False when the host is not reading (nothing ran)."""
        h = self.harness
        t_us = h.device_us
        self._scripted_inputs(t_us)
        theta, phi = self.plant.theta, self.plant.phi
        if self.robot is None:
            pins, thrust = self.plant.step(self.goal_rad())
        else:
            pins, thrust = self._robot_step()
        volts = adc_volts(np.concatenate(([pins.pot_v], pins.pressure_v)))
        millivolts = np.rint(np.clip(volts, 0.0, 5.0) * 1000).astype(int).tolist()
        if not self.wiper:
            millivolts[0] = 0
        h.set_inputs(millivolts, pins.load_counts + self.hung_counts)
        while h.run_us(TICK_US) == 0:
            time.sleep(0.001)  # the host has not read what was sent: wait, lose nothing
            self.wall_lag_s += 0.001
        self.history.add(t_us, theta, phi, thrust)
        self.ticks += 1
        if self.robot is not None or self.ticks % SNOOP_TICKS == 0:
            self.sync()  # the robot's every tick: its body starts afresh with each wave
        return True

    def _robot_step(self) -> tuple[PinValues, float]:
        """The robot's tick: each servo's goal from its own pin, the position sensor set."""
        assert self.robot is not None
        if self.watch.parks != self.robot_parks:
            self.robot_parks = self.watch.parks
            self.robot.restart_body()
        span = self.watch.current
        if span is not None and span.t0_us != self.robot_t0:
            self.robot_t0 = span.t0_us
            self.robot.start_swim()
        widths = [self.harness.servo_us(i) for i in range(1, self.robot.servos)]
        step = self.robot.step([self.goal_rad(), *goals_of_widths(widths)])
        self.harness.set_analog_mv(POSITION_CHANNEL, position_millivolts(step.position_v))
        return step.pins, step.thrust_n

    def sync(self) -> None:
        """Read the wire's bytes so far: waves started and ended, their truths cut."""
        self.watch.feed(self.harness.snoop(0), self.harness.snoop(1))
        self._keep_truths()

    def _keep_truths(self) -> None:
        w = self.watch
        while w.finished:
            span = w.finished.popleft()
            self.truths[span.start.tag] = self.history.cut(span)
            self._write_truth(span.start.tag)
            while len(self.truths) > KEEP_WAVES:
                self.truths.pop(next(iter(self.truths)))
        # Keep the motion of the wave playing, and a little before it.
        keep_from = w.current.t0_us - TICK_US if w.current else self.harness.device_us - 100_000
        if len(self.history.t_us) > 2000:
            self.history.trim_before(keep_from)

    def _write_truth(self, tag: int) -> None:
        if self.truth_dir is None:
            return
        path = self.truth_dir / f"{self.truths_written:04d}-tag{tag}.npz"
        self.truths_written += 1
        partial = path.with_name(path.name + ".partial")
        partial.write_bytes(self.truths[tag])
        partial.replace(path)  # a reader never sees half a file

    def hang(self, grams: float) -> int:
        """A mass of ``grams`` hung on the load cell (0: none); the counts it adds."""
        newton = grams / 1000.0 * STANDARD_GRAVITY
        self.hung_counts = round(newton * self.plant.cpn)
        return self.hung_counts

    def probe(self) -> dict[str, object]:
        s = self.harness.stats()
        return {
            "device_us": self.harness.device_us,
            "cycles": int(s.cycles),
            "slept_cycles": int(s.slept_cycles),
            "pulse_us": self.harness.pulse_us,
            "uart_out": int(s.uart_out),
            "uart_in": int(s.uart_in),
            "isr_max": list(s.isr_max),
            "isr_count": [int(c) for c in s.isr_count],
            "isr_cycles": [int(c) for c in s.isr_cycles],
            "hx_conversions": int(s.hx_conversions),
            "triggers": self.harness.triggers(),
            "sync_rises": self.harness.sync_rises(),
            "pulses": self.harness.pulses(),
            # the robot build's D10 and D11, as "pulses" is D9's
            "servo_pulses": [self.harness.servo_pulses(i) for i in (1, 2)] if self.robot else [],
            "wall_lag_s": self.wall_lag_s,
            "f_cpu": F_CPU,
        }


def _place(sim: CoSimulation, text: str) -> str:
    """``place METRES``: the robot's body moved to so far from where the wave began, at rest
    (on the rod it stays there): a known position for the position channel."""
    try:
        metres = float(text)
    except ValueError:
        return "ERROR place METRES: a number of metres\n"
    if sim.robot is None or not math.isfinite(metres):
        return "ERROR place: no robot, or not a finite distance\n"
    sim.robot.x, sim.robot.u, sim.robot.ticks = metres, 0.0, 0
    return f"PLACED {metres!r}\n"


def _answer(sim: CoSimulation, line: str, out: BinaryIO) -> None:
    words = line.split()
    if words[:1] == ["truth"] and len(words) == 2:
        sim.sync()  # the host saw WAVE_DONE: so has the wire
        blob = sim.truths.get(int(words[1]), b"")
        out.write(f"TRUTH {len(blob)}\n".encode() + blob)
    elif words[:1] == ["hang"] and len(words) == 2:
        try:
            out.write(f"HUNG {sim.hang(float(words[1]))}\n".encode())
        except (ValueError, OverflowError):
            out.write(b"ERROR hang GRAMS: a number of grams\n")
    elif words[:1] == ["place"] and len(words) == 2:
        out.write(_place(sim, words[1]).encode())
    elif words[:1] == ["probe"]:
        out.write(b"PROBE\n" + json.dumps(sim.probe()).encode() + b"\n")
    else:
        out.write(b"ERROR unknown request\n")
    out.flush()


def run(sim: CoSimulation) -> None:
    for _ in range(BOOT_TICKS):  # past the reset and hal_init: the UART now receives
        sim.tick()
    out = sys.stdout.buffer
    out.write(f"{sim.harness.pty}\n".encode())
    out.flush()
    # Read the descriptor itself (select, then os.read): no Python buffer may hold lines back.
    stdin = sys.stdin.fileno()
    pending = b""
    wall0 = time.monotonic()
    dev0 = sim.harness.device_us
    n = 0
    while True:
        sim.tick()
        n += 1
        if n % 10 == 0:
            ready, _, _ = select.select([stdin], [], [], 0)
            if ready:
                chunk = os.read(stdin, 4096)
                if not chunk:
                    return  # the host went away
                pending += chunk
                while b"\n" in pending:
                    line, pending = pending.split(b"\n", 1)
                    _answer(sim, line.decode(), out)
        ahead = (sim.harness.device_us - dev0) / 1e6 - (time.monotonic() - wall0)
        if ahead > 0.002:
            time.sleep(ahead - 0.001)
        elif ahead < -MAX_LAG_S:
            lag = -ahead - MAX_LAG_S
            wall0 += lag
            sim.wall_lag_s += lag


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", required=True)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--elf", default=str(DEFAULT_ELF))
    ap.add_argument("--no-wiper", action="store_true", help="no potentiometer on A0")
    ap.add_argument("--estop-after", type=float, help="e-stop closes (s after the 1st wave)")
    ap.add_argument("--estop-for", type=float, default=1.0, help="and opens after (s)")
    ap.add_argument("--jam-after", type=float, help="the servo jams (s after the 1st wave)")
    ap.add_argument("--truth-dir", type=Path, help="write each finished wave's truth here")
    ap.add_argument("--robot", choices=("static", "free"), help="the robot build's plant")
    args = ap.parse_args(argv)
    events = Events(args.estop_after, args.estop_for, args.jam_after)
    try:
        sim = CoSimulation(
            args.preset, args.seed, args.elf, not args.no_wiper, events, args.truth_dir, args.robot
        )
    except (OSError, RuntimeError, ValueError) as exc:
        print(f"ERROR {exc}", flush=True)
        return 2
    with contextlib.suppress(BrokenPipeError, KeyboardInterrupt):
        run(sim)
    return 0


if __name__ == "__main__":
    sys.exit(main())
