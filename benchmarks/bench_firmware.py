"""The compiled firmware's timing, measured in simulated CPU cycles (docs/firmware.md).

``python -m benchmarks.bench_firmware [seconds]`` boots the ELF under libsimavr with the
twin's plant (drivers.sim.simavr_process, unpaced: cycles do not depend on the wall clock),
plays a wave at 1 and 1.5 kHz (its max_rate_hz) with every channel and heartbeats from the
host, and reports:
each interrupt's worst and mean duration, the sampling instants' deviation from the ideal
grid (the start of channel 0's conversion, against t0 + k / rate), the share of the CPU
not asleep, and the UART's use of its 1 000 000 baud. Then it floods the UART with STATUS
frames back to back for 2 s during a wave at 1 and 1.5 kHz (docs/firmware.md, "Under a
flood")
and reports the frames answered, counted unanswered and lost, the samples that arrived, and
the longest pass of the main loop (the most cycles between two watchdog kicks).
"""

from __future__ import annotations

import sys

import numpy as np
import serial

from benchmarks._table import print_table
from drivers import protocol as p
from drivers.sim.cosim import DEFAULT_ELF, F_CPU, ensure_built
from drivers.sim.simavr_process import BOOT_TICKS, CoSimulation

VECTORS = {11: "TIMER1_COMPA (servo)", 12: "TIMER1_COMPB (sample)", 13: "TIMER1_OVF (clock)",
           18: "USART_RX", 19: "USART_UDRE", 21: "ADC (chain)"}  # fmt: skip
BAUD = 1_000_000


def stream(rate_hz: int, seconds: float) -> dict[str, object]:
    sim = CoSimulation("dragonskin", 1, str(DEFAULT_ELF))
    for _ in range(BOOT_TICKS):
        sim.tick()
    port = serial.Serial(sim.harness.pty, BAUD, timeout=0)
    parser = p.FrameParser()

    def until(kind: int) -> None:
        for _ in range(100_000):
            sim.tick()
            if any(f.type == kind for f in parser.feed(port.read(4096))):
                return
        raise RuntimeError(f"no frame of type {kind:#x}")

    port.write(p.encode_frame(p.Msg.SET_RATE, 1, p.RATE_STRUCT.pack(rate_hz)))
    until(p.Msg.ACK)
    cycles = max(1, round(seconds * 2.0))
    port.write(p.encode_frame(p.Msg.START_WAVE, 2, p.pack_wave_start(
        p.WaveStart(2.0, 0.35, 0.0, 0, cycles, 1))))  # fmt: skip
    until(p.Msg.ACK)
    s0, c_start = sim.harness.stats(), sim.harness.cycles
    seq, done = 3, False
    while not done:
        for _ in range(200):  # a heartbeat every 0.2 s, as the driver sends them
            sim.tick()
            if any(f.type == p.Msg.WAVE_DONE for f in parser.feed(port.read(4096))):
                done = True
                break
        port.write(p.encode_frame(p.Msg.HEARTBEAT, seq))
        seq += 1
    s1 = sim.harness.stats()
    port.close()
    span = s1.cycles - s0.cycles
    trig = np.array([c for c in sim.harness.triggers() if c >= c_start], dtype=np.int64)
    period = F_CPU / rate_hz
    dev = (trig - trig[0]) - np.arange(trig.size) * period
    isr = {
        v: (
            int(s1.isr_max[v]),
            (s1.isr_cycles[v] - s0.isr_cycles[v]) / max(1, s1.isr_count[v] - s0.isr_count[v]),
            (s1.isr_count[v] - s0.isr_count[v]) / (span / F_CPU),
        )
        for v in VECTORS
    }
    return {
        "cpu": 1.0 - (s1.slept_cycles - s0.slept_cycles) / span,
        "jitter_cycles": float(dev.max() - dev.min()),
        "uart": (s1.uart_out - s0.uart_out) * 10 / (span / F_CPU) / BAUD,
        "isr": isr,
        "samples": int(trig.size),
    }


def flood(rate_hz: int, seconds: float = 2.0) -> dict[str, float]:
    """STATUS frames back to back for ``seconds`` during a wave at ``rate_hz``."""
    sim = CoSimulation("dragonskin", 1, str(DEFAULT_ELF))
    for _ in range(BOOT_TICKS):
        sim.tick()
    port = serial.Serial(sim.harness.pty, BAUD, timeout=0)
    parser = p.FrameParser()
    frames: list[p.Frame] = []

    def run(ms: int) -> None:
        for _ in range(ms):
            sim.tick()
            frames.extend(parser.feed(port.read(1 << 16)))

    port.write(p.encode_frame(p.Msg.SET_RATE, 1, p.RATE_STRUCT.pack(rate_hz)))
    port.write(p.encode_frame(p.Msg.START_WAVE, 2, p.pack_wave_start(
        p.WaveStart(1.0, 0.2, 0.0, 0, 3, 1))))  # fmt: skip
    run(50)
    written = sent = 0
    c0 = sim.harness.cycles
    for _ in range(round(seconds * 1000)):
        while written - sim.harness.stats().uart_in < 400:  # the UART's input never idles
            written += port.write(p.encode_frame(p.Msg.STATUS, 10_000 + sent))
            sent += 1
        run(1)
    span_s = (sim.harness.cycles - c0) / F_CPU
    run(1000)
    port.write(p.encode_frame(p.Msg.STATUS, 3))
    run(50)
    stats = sim.harness.stats()
    port.close()
    acks = [p.unpack_ack(f.payload) for f in frames if f.type == p.Msg.ACK]
    answered = sum(1 for t, s, _d in acks if t == p.Msg.STATUS and s >= 10_000)
    counted = p.unpack_status(next(d for _t, s, d in acks if s == 3)).host_frames_rejected
    data = sum(1 for f in frames if f.type == p.Msg.DATA)
    return {
        "per_s": sent / span_s, "answered": answered / sent, "counted": counted / sent,
        "lost": (sent - answered - counted) / sent, "samples": data,
        "expected": 3 * rate_hz, "gap_ms": stats.max_kick_gap / F_CPU * 1e3, "boots": stats.boots,
    }  # fmt: skip


def main() -> None:
    seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 2.0
    ensure_built()
    results = {rate: stream(rate, seconds) for rate in (1000, 1500)}
    rows = []
    for rate, r in results.items():
        rows.append([
            rate, r["samples"], f"{100 * r['cpu']:.1f} %",
            f"{r['jitter_cycles']:.0f} ({r['jitter_cycles'] / F_CPU * 1e6:.3f} us)",
            f"{100 * r['uart']:.1f} % (margin {100 * (1 - r['uart']):.0f} %)",
        ])  # fmt: skip
    print_table(
        "firmware at 16 MHz under libsimavr (all channels, heartbeats every 0.2 s)",
        ["rate Hz", "samples", "CPU busy", "sample jitter p-p, cycles", "UART use"],
        rows,
    )
    isr_rows = []
    for v, name in VECTORS.items():
        worst, mean, per_s = results[1000]["isr"][v]  # type: ignore[index]
        isr_rows.append([name, worst, f"{worst / 16:.1f}", f"{mean:.0f}", f"{per_s:.0f}"])
    print_table(
        "interrupts at 1 kHz: cycles from vector to reti (add ~7 for the entry)",
        ["vector", "worst cycles", "worst us", "mean cycles", "per second"],
        isr_rows,
    )

    floods = {rate: flood(rate) for rate in (1000, 1500)}
    print_table(
        "2 s of STATUS frames back to back during a wave (shares of the frames sent)",
        ["rate Hz", "frames/s", "answered", "counted", "lost", "samples", "longest pass ms",
         "boots"],
        [[rate, f"{r['per_s']:.0f}", f"{100 * r['answered']:.1f} %", f"{100 * r['counted']:.1f} %",
          f"{100 * r['lost']:.1f} %", f"{r['samples']:.0f} of {r['expected']:.0f}",
          f"{r['gap_ms']:.2f}", f"{r['boots']:.0f}"] for rate, r in floods.items()],
    )  # fmt: skip


if __name__ == "__main__":
    main()
