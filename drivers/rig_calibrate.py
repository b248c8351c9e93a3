"""The rig's calibrations, measured through the protocol as it is (docs/firmware.md, section 3).

Each step drives a :class:`~drivers.rig.SerialRig` with what protocol version 1 offers
(TARE, START_WAVE, the streamed samples) and returns its values and its raw data:

- **pressure**: the zero (TARE's mean counts, in kPa) and the noise (the standard deviation
  of two seconds at rest) of each channel;
- **servo**: the measured angle (potentiometer) against the commanded one, held by
  zero-amplitude waves at a set of offsets: a straight-line fit, gain and offset;
- **load**: the load cell's tare and counts per newton, from a known mass (two tares, without
  and with the mass hung) or, on a simulator, from the thrust it computes against the load
  counts it streams (the twin hangs no mass: see docs/firmware.md);
- **f0**: the tentacle's first natural frequency in the tank from a frequency sweep: waves of
  1.5 deg at 1.6 .. 3.2 Hz, the pressures' response at each wave's frequency (a lock-in) per
  radian of the measured servo angle, and f0 at its peak, refined by a parabola through
  the top of the curve (in water the drag damps the mode so much that a
  single-oscillator curve fits it worse than the peak itself: docs/firmware.md).
  Not a ring-down: protocol version 1 has no step command, and a wave's first
  sample starts where its own first command is (the simulated firmware starts each wave
  from rest there), so no clean free oscillation can be recorded.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from drivers.recording import Recording
from drivers.waveform import Waveform

STANDARD_GRAVITY = 9.80665  # m/s^2
HOLD_FREQUENCY_HZ = 0.5  # a zero-amplitude wave of one cycle: 2 s held at its offset
SERVO_ANGLES_DEG = (-20.0, -10.0, 0.0, 10.0, 20.0)  # inside the default SafetyLimits
THRUST_WAVES = ((2.0, 30.0), (3.0, 30.0), (4.0, 25.0))  # (Hz, deg): thrust on the simulator
THRUST_CYCLES = (2, 10)  # warm-up, measured
# After the mass is hung, before the tare with it: a hung mass swings, and the load cell's
# amplifier (an HX711 at 10-80 Hz) still holds a conversion from before it. Seen on the
# co-simulated board: a tare right after the hang read up to 2.5 % low (one 80 Hz
# conversion, 12.5 ms, of the tare's 0.5 s).
LOAD_SETTLE_S = 0.5

Announce = Callable[[str], None]


@dataclass
class StepResult:
    """One calibration's values (plain numbers, for the file) and its raw data (arrays)."""

    values: dict[str, Any]
    raw: dict[str, NDArray[Any]] = field(default_factory=dict)


def _hold(rig: Any, angle_deg: float, tag: int) -> Recording:
    """Two seconds held at ``angle_deg`` (from the parked centre: a step when not 0)."""
    wave = Waveform(HOLD_FREQUENCY_HZ, 0.0, math.radians(angle_deg), 0, 1)
    rec: Recording = rig.run(wave, trial_index=tag)
    return rec


def pressure_step(rig: Any, announce: Announce) -> StepResult:
    """Zero (TARE at rest) and noise (2 s at rest) of each pressure channel."""
    announce("pressure: tare at rest")
    tare = rig.tare(trial_index=0)
    announce("pressure: 2 s at rest")
    rest = _hold(rig, 0.0, 0)
    kpa = rest.pressure_kpa
    adc_bits = int(rig.calibration.pressure.adc_bits)
    values = {
        "adc_bits": adc_bits,
        "zero_kpa": [round(float(v), 4) for v in tare.pressure_kpa],
        "noise_kpa": [round(float(v), 5) for v in kpa.std(axis=0)],
        "kpa_per_count": float(rig.calibration.pressure.kpa_per_count),
    }
    return StepResult(values, {"pressure_rest_counts": rest.pressure_counts})


def servo_fit(commanded_deg: Sequence[float], measured_deg: Sequence[float]) -> dict[str, Any]:
    """Straight line measured = gain * commanded + offset (numpy's least squares)."""
    x = np.asarray(commanded_deg, dtype=np.float64)
    y = np.asarray(measured_deg, dtype=np.float64)
    gain, offset = np.polyfit(x, y, 1)
    residual = y - (gain * x + offset)
    return {
        "gain": round(float(gain), 5),
        "offset_deg": round(float(offset), 4),
        "max_residual_deg": round(float(np.abs(residual).max()), 4),
        "commanded_deg": [float(v) for v in x],
        "measured_deg": [round(float(v), 4) for v in y],
    }


def pot_counts(gain: float, offset_deg: float, minus90: int, plus90: int) -> tuple[int, int]:
    """``POT_COUNTS_MINUS90`` / ``PLUS90`` that make the firmware report the true angle.

    The firmware maps ``adc`` linearly: reported = -90 + (adc - minus90) * 180 / span. With
    reported = gain * true + offset, the adc at a true angle is minus90 + (reported + 90) /
    180 * span; at -90 and +90 deg that gives the new constants.
    """
    span = plus90 - minus90

    def adc(true_deg: float) -> int:
        return round(minus90 + (gain * true_deg + offset_deg + 90.0) / 180.0 * span)

    return adc(-90.0), adc(90.0)


def servo_step(
    rig: Any, announce: Announce, angles_deg: Sequence[float] = SERVO_ANGLES_DEG
) -> StepResult:
    """Hold each angle 2 s; the mean measured angle of the last 0.5 s against the commanded."""
    measured = []
    traces = []
    for angle in angles_deg:
        announce(f"servo: holding {angle:+.0f} deg")
        rec = _hold(rig, angle, 0)
        late = rec.t_s >= rec.t_s[-1] - 0.5
        measured.append(math.degrees(float(rec.measured_angle_rad[late].mean())))
        traces.append(rec.measured_angle_rad)
    n = min(len(t) for t in traces)
    raw = {"servo_measured_rad": np.stack([t[:n] for t in traces])}
    return StepResult(servo_fit(angles_deg, measured), raw)


def load_from_mass(
    rig: Any, mass_g: float, announce: Announce, ready: Callable[[], None]
) -> StepResult:
    """Counts per newton from a known mass: TARE without it, ``ready()``, TARE with it."""
    if not (math.isfinite(mass_g) and mass_g > 0):
        raise ValueError(f"mass must be a finite number of grams > 0, got {mass_g!r}")
    announce("load: tare without the mass")
    empty = rig.tare(trial_index=0).load_offset_counts
    ready()
    announce(f"load: tare with {mass_g:g} g hung")
    time.sleep(LOAD_SETTLE_S)
    loaded = rig.tare(trial_index=0).load_offset_counts
    newton = mass_g / 1000.0 * STANDARD_GRAVITY
    values = {
        "route": "known mass",
        "mass_g": mass_g,
        "offset_counts": round(empty, 1),
        "counts_per_newton": round((loaded - empty) / newton, 2),
    }
    return StepResult(values, {"load_tare_counts": np.array([empty, loaded])})


def load_from_thrust(rig: Any, announce: Announce) -> StepResult:
    """Counts per newton from the simulator's computed thrust against its streamed counts.

    Only a simulator knows the true force (``Recording.truth``); each wave's mean load
    counts over its measured cycles (tared) against its true mean thrust, a line through
    the origin (the tare).
    """
    announce("load: tare at rest")
    offset = rig.tare(trial_index=0).load_offset_counts
    counts, thrust = [], []
    for i, (f_hz, a_deg) in enumerate(THRUST_WAVES):
        announce(f"load: wave {f_hz:g} Hz, {a_deg:g} deg against the simulator's thrust")
        wave = Waveform(f_hz, math.radians(a_deg), 0.0, *THRUST_CYCLES)
        rec = rig.run(wave, trial_index=i + 1)
        if rec.truth is None:
            raise ValueError(
                "load: this rig computes no thrust of its own (not a simulator): "
                "give the known mass (--mass-g)"
            )
        t0 = THRUST_CYCLES[0] / f_hz
        window = (rec.t_s >= t0) & (rec.t_s < t0 + THRUST_CYCLES[1] / f_hz)
        counts.append(float(rec.load_counts[window].mean()) - offset)
        thrust.append(float(rec.truth.thrust_mean_n))
    c, t = np.array(counts), np.array(thrust)
    values = {
        "route": "simulator thrust",
        "offset_counts": round(offset, 1),
        "counts_per_newton": round(float(c @ t / (t @ t)), 2),
        "thrust_n": [round(v, 5) for v in thrust],
    }
    return StepResult(values, {"load_mean_counts": c, "load_true_thrust_n": t})


SWEEP_HZ = tuple(round(1.6 + 0.2 * i, 2) for i in range(9))  # 1.6 .. 3.2 Hz
SWEEP_AMPLITUDE_DEG = 1.5  # small: the drag, quadratic in speed, damps a larger wave flat
SWEEP_WARMUP_S = 2.0  # the transient of the last frequency dies out (zeta ~ 0.05: ~1.4 s)
SWEEP_MEASURED_S = 2.0


def fundamental(t_s: NDArray[np.float64], y: NDArray[np.float64], f_hz: float) -> complex:
    """The complex amplitude of ``y`` at ``f_hz`` (a lock-in over whole cycles)."""
    z = np.exp(-2j * math.pi * f_hz * t_s)
    return complex(2.0 * np.mean((y - y.mean()) * z))


PEAK_FRACTION = 0.85  # the points of the response's top fitted by the parabola


def resonance_fit(freqs_hz: ArrayLike, gain: ArrayLike) -> dict[str, float]:
    """The frequency of the largest response: the vertex of a parabola fitted (numpy's least
    squares) through every point within ``PEAK_FRACTION`` of the largest gain, and at least
    the largest and its two neighbours; kept inside the points fitted."""
    f = np.asarray(freqs_hz, dtype=np.float64)
    g = np.asarray(gain, dtype=np.float64)
    top = int(np.argmax(g))
    use = g >= PEAK_FRACTION * g[top]
    use[max(top - 1, 0) : top + 2] = True
    a, b, _c = np.polyfit(f[use], g[use], 2)
    vertex = -b / (2.0 * a) if a < 0 else f[top]
    return {
        "f0_hz": float(np.clip(vertex, f[use].min(), f[use].max())),
        "peak_measured_hz": float(f[top]),
    }


def f0_step(rig: Any, announce: Announce, freqs_hz: Sequence[float] = SWEEP_HZ) -> StepResult:
    """A sweep of small waves: the pressures' response per radian of the servo at each
    frequency (the channel that responds most), f0 from the fitted resonance curve."""
    gains = []
    for i, f_hz in enumerate(freqs_hz):
        announce(f"f0: {f_hz:g} Hz, {SWEEP_AMPLITUDE_DEG:g} deg")
        warm, meas = math.ceil(SWEEP_WARMUP_S * f_hz), math.ceil(SWEEP_MEASURED_S * f_hz)
        wave = Waveform(f_hz, math.radians(SWEEP_AMPLITUDE_DEG), 0.0, warm, meas)
        rec = rig.run(wave, trial_index=i + 1)
        window = rec.t_s >= warm / f_hz
        t = rec.t_s[window]
        servo = abs(fundamental(t, rec.measured_angle_rad[window], f_hz))
        gains.append(
            [abs(fundamental(t, rec.pressure_kpa[window, c], f_hz)) / servo for c in range(3)]
        )
    g = np.array(gains)
    channel = int(np.argmax(g.max(axis=0)))
    fit = resonance_fit(freqs_hz, g[:, channel])
    values = {
        "route": "frequency sweep",
        "amplitude_deg": SWEEP_AMPLITUDE_DEG,
        "channel": channel + 1,
        "f0_hz": round(fit["f0_hz"], 4),
        "peak_measured_hz": fit["peak_measured_hz"],
        "frequencies_hz": [float(f) for f in freqs_hz],
        "kpa_per_rad": [round(float(v), 4) for v in g[:, channel]],
    }
    return StepResult(values, {"f0_sweep_hz": np.asarray(freqs_hz), "f0_sweep_kpa_per_rad": g})
