"""The twin's mechanics against physics it must obey, computed here independently.

- Without damping or drag the Lagrangian chain conserves energy (kinetic energy recomputed
  here from the link centroids' velocities, not from the kernel's mass matrix); with them,
  energy only decays.
- Small free vibrations ring at the linear modal frequencies of M and K built here from the
  link properties and solved with scipy.linalg.eigh.
- The preset's first bending frequency in air is f0 (measured from a plucked free decay).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import numpy as np
import pytest
import scipy.linalg
from scipy.signal import find_peaks

from drivers.sim import physics
from drivers.sim.presets import AIR_DENSITY_KG_M3, PRESETS
from drivers.sim.twin import Twin


def _energy(chain: physics.Chain, phi: np.ndarray, dphi: np.ndarray) -> np.ndarray:
    """T + V from first principles: centroid r_j = sum_{i<j} l_i e(phi_i) + c_j e(phi_j)."""
    n = chain.n
    e_prime_x, e_prime_y = -np.cos(phi), -np.sin(phi)  # d/dphi of e = (-sin, cos)
    kin = np.zeros(phi.shape[0])
    for j in range(n):
        lever = np.append(chain.lengths[:j], chain.centroid[j])
        vx = (lever * dphi[:, : j + 1] * e_prime_x[:, : j + 1]).sum(axis=1)
        vy = (lever * dphi[:, : j + 1] * e_prime_y[:, : j + 1]).sum(axis=1)
        v_normal = vx * e_prime_x[:, j] + vy * e_prime_y[:, j]  # onto the link's normal
        kin += 0.5 * chain.mass[j] * (vx**2 + vy**2) + 0.5 * chain.added_mass[j] * v_normal**2
        kin += 0.5 * (chain.inertia[j] + chain.added_inertia[j]) * dphi[:, j] ** 2
    bend = np.diff(np.concatenate([np.zeros((phi.shape[0], 1)), phi], axis=1), axis=1)
    return kin + 0.5 * (bend**2 * chain.stiffness).sum(axis=1)


def _free_run(twin: Twin, chain: physics.Chain, phi0, seconds: float, rate: float = 1000.0):
    cmd = np.zeros(round(seconds * rate))
    _servo, phi, dphi, _thrust = twin.simulate(cmd, rate, chain=chain, phi0=phi0)
    return phi, dphi


def _lossless(params) -> Twin:
    return Twin(replace(params, damping_ratio=0.0, drag_coefficient=0.0, friction_coefficient=0.0))


def test_energy_is_conserved_without_damping_or_drag() -> None:
    # Large bend (0.8 rad at the tip) in water: nonlinear inertia and added mass both at work.
    twin = _lossless(PRESETS["dragonskin"])
    chain = twin.chain
    phi0 = np.linspace(0.05, 0.8, chain.n)
    # A fine rate so RK4's own error stays far below what a wrong inertia term would cause.
    phi, dphi = _free_run(twin, chain, phi0, seconds=1.0, rate=20000.0)
    energy = _energy(chain, phi, dphi)
    assert np.max(np.abs(energy - energy[0])) / energy[0] < 1e-6


def test_energy_only_decays_with_damping_and_drag() -> None:
    twin = Twin.from_preset("dragonskin")
    chain = twin.chain
    phi0 = np.linspace(0.05, 0.8, chain.n)
    phi, dphi = _free_run(twin, chain, phi0, seconds=3.0)
    energy = _energy(chain, phi, dphi)
    # Dissipation can only remove energy: never rises by more than the integrator's noise.
    assert np.max(np.diff(energy)) <= 1e-6 * energy[0]
    assert energy[-1] < 0.01 * energy[0]


def _linear_modes(chain: physics.Chain) -> np.ndarray:
    """Natural frequencies (Hz) about the straight shape, from the link data alone."""
    n = chain.n
    lever = np.zeros((n, n))  # x-velocity of centroid j per unit rate of angle i, at rest
    for j in range(n):
        lever[j, :j] = chain.lengths[:j]
        lever[j, j] = chain.centroid[j]
    mass = lever.T @ np.diag(chain.mass + chain.added_mass) @ lever
    mass += np.diag(chain.inertia + chain.added_inertia)
    stiff = np.zeros((n, n))
    for j in range(n):  # spring j between angle j-1 (or the clamp) and angle j
        stiff[j, j] += chain.stiffness[j]
        if j > 0:
            stiff[j - 1, j - 1] += chain.stiffness[j]
            stiff[j, j - 1] -= chain.stiffness[j]
            stiff[j - 1, j] -= chain.stiffness[j]
    return np.sqrt(scipy.linalg.eigh(stiff, mass, eigvals_only=True)) / (2.0 * math.pi)


def _spectral_peaks(signal: np.ndarray, rate: float, count: int) -> np.ndarray:
    """The ``count`` strongest spectral peaks (Hz), refined by parabolic interpolation."""
    x = (signal - signal.mean()) * np.hanning(signal.size)
    spec = np.abs(np.fft.rfft(x, 8 * signal.size))
    freq = np.fft.rfftfreq(8 * signal.size, 1.0 / rate)
    idx, _ = find_peaks(spec)
    idx = idx[np.argsort(spec[idx])[::-1][:count]]
    out = []
    for i in idx:
        a, b, c = np.log(spec[i - 1 : i + 2])
        out.append(freq[i] + 0.5 * (a - c) / (a - 2 * b + c) * (freq[1] - freq[0]))
    return np.sort(np.array(out))


@pytest.mark.parametrize("medium", ["air", "water"])
def test_small_free_vibration_rings_at_the_linear_modal_frequencies(medium: str) -> None:
    params = PRESETS["dragonskin"]
    if medium == "air":
        params = replace(params, fluid_density_kg_m3=AIR_DENSITY_KG_M3)
    twin = _lossless(params)
    chain = twin.chain
    expected = _linear_modes(chain)[:3]
    # A small (1 mrad-scale) deflection that excites the first modes with comparable energy.
    rng = np.random.default_rng(0)
    phi0 = 1e-3 * np.cumsum(rng.standard_normal(chain.n))
    rate = 500.0
    phi, _ = _free_run(twin, chain, phi0, seconds=30.0, rate=rate)
    # Several points along the body, so no mode sits on a node of the one we listen to.
    signal = physics.centerline(chain.lengths, phi)[:, 1:, 0]
    found = []
    for f in expected:
        peaks = np.concatenate([_spectral_peaks(signal[:, k], rate, 6) for k in (3, 7, -1)])
        found.append(peaks[np.argmin(np.abs(peaks - f))])
    np.testing.assert_allclose(found, expected, rtol=5e-3)


@pytest.mark.parametrize("material", ["dragonskin", "ecoflex"])
def test_first_bending_frequency_in_air_is_the_presets_f0(material: str) -> None:
    twin = Twin.from_preset(material)
    chain = twin.chain_in_air
    phi0 = np.linspace(0.0, 0.05, chain.n)  # pluck: a gentle bend, then let go
    rate = 1000.0
    phi, _ = _free_run(twin, chain, phi0, seconds=4.0, rate=rate)
    tip_x = physics.centerline(chain.lengths, phi)[:, -1, 0]
    # Period from the zero crossings of the (slightly damped) decay.
    sign = np.signbit(tip_x)
    crossings = np.flatnonzero(sign[1:] != sign[:-1])
    t = crossings / rate
    f = (len(t) - 1) / (2.0 * (t[-1] - t[0]))
    assert abs(f - twin.params.f0_hz) / twin.params.f0_hz < 0.03


def test_the_servo_angle_drives_a_rigid_rotation_when_very_stiff() -> None:
    # A tentacle 10^4 times stiffer follows the base rigidly: the tip sits on the circle of
    # radius L at the servo's angle (the clamp's kinematics, nothing else).
    stiff = replace(PRESETS["dragonskin"], f0_hz=300.0)
    twin = Twin(stiff)
    rate = 2000.0
    t = np.arange(round(1.0 * rate)) / rate
    servo, phi, _dphi, _thrust = twin.simulate(0.3 * np.sin(2 * math.pi * t), rate)
    tip = physics.centerline(twin.chain.lengths, phi)[:, -1, :]
    expected = twin.params.length_m * np.stack([-np.sin(servo), np.cos(servo)], axis=1)
    assert np.max(np.abs(tip - expected)) < 2e-4  # 0.2 mm on 220 mm


@pytest.mark.slow
def test_calibrated_twin_shows_the_documented_fig5_behaviours() -> None:
    """The calibration's claims (docs/twin-calibration.md) on a coarse grid."""
    twin = Twin.from_preset("dragonskin")
    ratios = [0.1, 0.4, 0.6, 1.0, 1.4]
    grid = {
        a: [twin.true_metrics(r * twin.params.f0_hz, math.radians(a)) for r in ratios]
        for a in (10.0, 30.0)
    }
    for rows in grid.values():
        # The project's definition (the lab-frame tangent angle, affine) peaks near 0.4 f0 ...
        twi = [m["twi"] for m in rows]
        assert twi[1] > twi[2] and twi[1] > max(twi[0], twi[3], twi[4]) + 0.1
        # ... the lab-frame displacement's (the definition before issue 16) near 1 f0.
        disp = [m["twi_lab_affine"] for m in rows]
        assert disp[3] > max(disp[:3]) and disp[3] > disp[4] + 0.02
        tip = [m["tip_deflection_root_affine"] for m in rows]
        assert tip[0] < tip[2] < tip[3]  # grows with f ...
        assert abs(tip[4] - tip[3]) < 0.1 * tip[3]  # ... and has levelled off by 1.4 f0
        thrust = [m["thrust_mean"] for m in rows]
        assert all(b > a > 0 for a, b in itertools.pairwise(thrust))
    for lo, hi in zip(grid[10.0], grid[30.0], strict=True):
        assert hi["thrust_mean"] > lo["thrust_mean"]
        assert hi["tip_deflection_root_affine"] > lo["tip_deflection_root_affine"]
