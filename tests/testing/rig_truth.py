"""The twin's own calibration, as the tests of ``tentacle rig calibrate`` check it against:
never the calibrate code's output.

- ``first_mode_in_water_hz``: the tentacle's first bending mode in water, from the twin's
  linearised mass and stiffness matrices (scipy's generalised eigenproblem);
- ``plant_pot_counts``: the servo's potentiometer as the simavr plant wires it (0.5 V at
  -90 deg, 4.5 V at +90 deg on a 5 V, 10-bit ADC), in ADC counts.

Tolerances (docs/firmware.md, section 3): counts per newton within 2.5 %; servo gain within
0.5 % (sim) and 1 % (simavr), offset within 0.2 deg; POT_COUNTS within 2 counts of the
plant's wiring; f0 between 0.95 and 1.15 times the first mode in water.
"""

from __future__ import annotations

import math

import scipy.linalg

from drivers.sim import plant
from drivers.sim.twin import Twin

F0_RATIO = (0.95, 1.15)  # the response's peak lies above the undamped mode


def first_mode_in_water_hz(twin: Twin) -> float:
    chain = twin.chain
    w2 = scipy.linalg.eigh(
        chain.linear_stiffness_matrix(),
        chain.linear_mass_matrix(),
        eigvals_only=True,
        subset_by_index=[0, 0],
    )[0]
    return math.sqrt(w2) / (2.0 * math.pi)


def plant_pot_counts() -> tuple[float, float]:
    """ADC counts of the plant's wiper at -90 and +90 deg (5 V reference, 10 bits)."""
    full = (1 << 10) - 1
    low = plant.POT_V_AT_MINUS90
    high = low + math.pi * plant.POT_V_PER_RAD
    return low / 5.0 * full, high / 5.0 * full
