"""``tentacle twin fit`` on hidden rigs: how well the fit recovers a perturbed twin.

``python -m benchmarks.twin_fit_study [--cases N]``

Each case is a Dragon Skin twin whose stiffness (Young's modulus: f0 scales with its square
root), drag coefficient and servo lag (1 / servo_gain_per_s) are multiplied by 0.7 or 1.3,
all eight corners of that box (``--cases`` takes the first N). The hidden twin records three
trials as the rig's host stores them (tests.testing.recordings.rig_recording: encoder angle,
tared load cell, converted pressures; 1 + 3 cycles at 1.0 Hz / 20 deg, 2.0 Hz / 20 deg,
3.0 Hz / 14 deg), ``fit_twin`` fits the base preset to them, and the fitted twin's true
metrics are compared with the hidden twin's at three held-out settings (1.5 Hz / 17 deg,
2.5 Hz / 23 deg, 0.8 Hz / 29 deg). The table: each perturbed parameter's error (%) and
reported 1-sigma (%), the parameters flagged unidentifiable, and the held-out errors (largest
of the three settings: TWI absolute, tip deflection and thrust relative).
"""

from __future__ import annotations

import argparse
import itertools
import math
from dataclasses import replace

from benchmarks._table import print_table
from drivers.sim.presets import PRESETS, TwinParams
from drivers.sim.twin import Twin
from drivers.sim.twin_fit import fit_twin
from drivers.waveform import Waveform
from tests.testing.recordings import rig_recording

RECORDED = [(1.0, 0.35), (2.0, 0.35), (3.0, 0.25)]
HELD_OUT = [(1.5, 0.3), (2.5, 0.4), (0.8, 0.5)]
NAMES = ("f0_hz", "drag_coefficient", "servo_gain_per_s")


def hidden_params(stiffness: float, drag: float, lag: float) -> TwinParams:
    base = PRESETS["dragonskin"]
    return replace(
        base,
        f0_hz=base.f0_hz * math.sqrt(stiffness),
        drag_coefficient=base.drag_coefficient * drag,
        servo_gain_per_s=base.servo_gain_per_s / lag,
    )


def one_case(stiffness: float, drag: float, lag: float) -> list[object]:
    hidden = Twin(hidden_params(stiffness, drag, lag), seed=7)
    waves = [Waveform(f, a, warmup_cycles=1, measured_cycles=3) for f, a in RECORDED]
    recs = [rig_recording(hidden, w, k) for k, w in enumerate(waves)]
    fit = fit_twin(PRESETS["dragonskin"], recs)
    row: list[object] = [f"{stiffness:g} / {drag:g} / {lag:g}"]
    for name in NAMES:
        err = 100 * (fit.fitted[name] / getattr(hidden.params, name) - 1)
        row.append(f"{err:+.2f} ({100 * fit.relative_sd[name]:.2f})")
    model = Twin(fit.params)
    twi = tip = thrust = 0.0
    for f, a in HELD_OUT:
        t, p = hidden.true_metrics(f, a), model.true_metrics(f, a)
        twi = max(twi, abs(p["twi"] - t["twi"]))
        tip = max(tip, abs(p["tip_deflection"] / t["tip_deflection"] - 1))
        thrust = max(thrust, abs(p["thrust_mean"] / t["thrust_mean"] - 1))
    row += [", ".join(fit.unidentifiable) or "-", f"{twi:.4f}", f"{100 * tip:.2f}"]
    return [*row, f"{100 * thrust:.2f}", fit.evaluations]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    ap.add_argument("--cases", type=int, default=8)
    args = ap.parse_args(argv)
    corners = list(itertools.product((0.7, 1.3), repeat=3))[: args.cases]
    rows = [one_case(*c) for c in corners]
    columns = [
        "stiffness / drag / lag factor",
        "f0 err % (sd %)",
        "Cd err % (sd %)",
        "servo gain err % (sd %)",
        "unidentifiable",
        "held-out TWI err",
        "tip err %",
        "thrust err %",
        "evaluations",
    ]
    print_table("twin fit on hidden rigs (Dragon Skin base)", columns, rows)


if __name__ == "__main__":
    main()
