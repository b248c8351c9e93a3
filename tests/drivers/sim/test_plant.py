"""The co-simulation's stepped plant against the twin's batch integration.

The independent truth is ``Twin.simulate`` / ``Twin.sensor_streams``: the whole trial
integrated in one call from the known commanded wave. Stepping the same models one
millisecond at a time, from the same goals, must give the same motion, and with the noise
switched off the same pressures and load counts: the only difference the co-simulation
allows itself is where the goal comes from (the firmware's servo pulses).
"""

from __future__ import annotations

import numpy as np

from drivers.sim.plant import SteppedPlant
from drivers.sim.twin import Twin
from drivers.waveform import triangle

NOISELESS = {
    "pressure_noise_kpa": 0.0,
    "pressure_drift_kpa": 0.0,
    "out_of_plane_fraction": 0.0,
    "out_of_plane_curvature_per_m": 0.0,
    "load_noise_n": 0.0,
}


def stepped(twin: Twin, goal: np.ndarray) -> tuple[np.ndarray, ...]:
    plant = SteppedPlant(twin)
    servo, phi, thrust, kpa, load = [], [], [], [], []
    cal = twin.calibration.pressure
    for g in goal[:-1]:
        servo.append(plant.theta)
        phi.append(plant.phi)
        pins, f = plant.step(g)
        thrust.append(f)
        kpa.append((pins.pressure_v / cal.supply_v - cal.offset_fraction) / cal.sensitivity_per_kpa)
        load.append(pins.load_counts)
    return tuple(np.asarray(x) for x in (servo, phi, thrust, kpa, load))


def test_stepping_gives_the_batch_motion_and_sensors() -> None:
    twin = Twin.from_preset("dragonskin", seed=1, **NOISELESS)
    goal = 0.25 * triangle(3.0 * np.arange(1200) / 1000.0)  # 3 Hz, 0.25 rad, 1.2 s
    servo, phi, _dphi, thrust = twin.simulate(goal, 1000.0)
    p_kpa, _counts, load_counts, _theta = twin.sensor_streams(servo, phi, thrust, 1000.0, 0)
    s_servo, s_phi, s_thrust, s_kpa, s_load = stepped(twin, goal)
    m = len(goal) - 1
    np.testing.assert_allclose(s_servo, servo[:m], rtol=0, atol=1e-12)
    np.testing.assert_allclose(s_phi, phi[:m], rtol=0, atol=1e-12)
    np.testing.assert_allclose(s_thrust, thrust[:m], rtol=0, atol=1e-12)
    np.testing.assert_allclose(s_kpa, p_kpa[:m], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(s_load, load_counts[:m])
    assert np.ptp(s_kpa, axis=0).min() > 0.1  # the bending did move every sensor


def test_the_noise_is_the_twins_in_size() -> None:
    # At rest, the stepped sensor noise has the twin's white-noise size per sample.
    twin = Twin.from_preset("dragonskin", seed=4)
    *_, kpa, _load = stepped(twin, np.zeros(4001))
    per_sample = np.diff(kpa, axis=0).std(axis=0) / np.sqrt(2)
    np.testing.assert_allclose(per_sample, twin.params.pressure_noise_kpa, rtol=0.1)
