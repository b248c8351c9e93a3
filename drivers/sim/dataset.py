"""Training and test recordings for the shape estimator, made on the twin the paper's way.

The paper (Sec. II-D): the root is driven for 100 s "with a randomized variable amplitude in
the range [-30, 30] deg each cycle with motor speed varying gradually from 12 to 80 RPM"; the
test recording is made the same way and lasts 40 s. Here each cycle's amplitude is drawn
uniformly from [-30, 30] deg (a negative amplitude starts the cycle downward), and the motor
speed follows a monotone (PCHIP) interpolation through random knots in [12, 80] RPM spaced a
few seconds apart, so it changes gradually and never leaves the range. The servo plays the
resulting triangle-like path at that speed.

Labels are what the video pipeline would give: the true centerline at the camera's frame
rate in the root frame, fitted with the affine model (q) and the cubic (c). Pressures and the
base angle are what the host would read: the twin's raw counts through drivers.calibration.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict
from importlib import metadata

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import PchipInterpolator

from drivers.sim.preset_file import preset_params
from drivers.sim.twin import Twin
from drivers.waveform import triangle
from estimators.dataset import ShapeDataset

AMPLITUDE_RANGE_DEG = (-30.0, 30.0)
SPEED_RANGE_RPM = (12.0, 80.0)
SPEED_KNOT_SPACING_S = 4.0  # how often the speed profile picks a new target
KINDS = ("train", "test")


def _software_version() -> str:
    try:
        return metadata.version("tentacle")
    except metadata.PackageNotFoundError:
        return "unknown"


def random_command(
    duration_s: float, sample_rate_hz: float, rng: np.random.Generator
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The commanded angle (rad) and motor speed (rad/s) per sample of the paper's recipe."""
    n = round(duration_s * sample_rate_hz)
    t = np.arange(n) / sample_rate_hz
    n_knots = math.ceil(duration_s / SPEED_KNOT_SPACING_S) + 2
    knot_t = np.arange(n_knots) * SPEED_KNOT_SPACING_S
    knot_rpm = rng.uniform(*SPEED_RANGE_RPM, n_knots)
    speed = PchipInterpolator(knot_t, knot_rpm)(t) * (2.0 * math.pi / 60.0)
    # Path length travelled by the shaft; cycle k spans 4|a_k| of it.
    path = np.concatenate(([0.0], np.cumsum(speed[:-1]) / sample_rate_hz))
    lo, hi = np.deg2rad(AMPLITUDE_RANGE_DEG)
    amps: list[float] = []
    total = 0.0
    while total <= path[-1]:
        a = float(rng.uniform(lo, hi))
        amps.append(a)
        total += 4.0 * abs(a)
    amp = np.asarray(amps)
    ends = np.cumsum(4.0 * np.abs(amp))
    k = np.minimum(np.searchsorted(ends, path, side="right"), amp.size - 1)
    starts = ends - 4.0 * np.abs(amp)
    span = np.maximum(4.0 * np.abs(amp[k]), 1e-12)
    phase = (path - starts[k]) / span
    return amp[k] * triangle(phase), speed


def labelled_dataset(
    twin: Twin,
    command: NDArray[np.float64],
    sample_rate_hz: float,
    *,
    camera_fps: float,
    trial_index: int,
    provenance: dict,
) -> ShapeDataset:
    """Play ``command`` (rad, one per sample) on ``twin`` and label it as the paper did:
    pressures as the host sees them (the ADC counts converted back), the servo's encoder
    reading, and the affine and cubic fits of the true centerline at ``camera_fps``."""
    servo, phi, _dphi, thrust = twin.simulate(command, sample_rate_hz)
    _kpa, pressure_counts, _load, _theta = twin.sensor_streams(
        servo, phi, thrust, sample_rate_hz, trial_index=trial_index
    )
    cal = twin.calibration
    t = np.arange(servo.size) / sample_rate_hz
    t_cam, q, c, _base = twin.camera_labels(t, servo, phi, fps=camera_fps)
    return ShapeDataset(
        sensor_t_s=t,
        pressure_kpa=cal.pressure.to_kpa(pressure_counts),
        base_angle_rad=cal.servo.to_rad(cal.servo.to_counts(servo)),
        label_t_s=t_cam,
        label_q=q,
        label_poly_c=c,
        label_valid=np.ones(t_cam.size, dtype=bool),
        length_m=twin.params.length_m,
        material=twin.params.material,
        sample_rate_hz=float(sample_rate_hz),
        camera_fps=float(camera_fps),
        provenance=provenance,
    )


def make_training_dataset(
    material: str,
    duration_s: float,
    seed: int,
    sample_rate_hz: float = 1000.0,
    camera_fps: float = 60.0,
    *,
    kind: str = "train",
    twin_overrides: Mapping[str, float] | None = None,
) -> ShapeDataset:
    """A recording of ``duration_s`` on the ``material`` twin with camera labels.

    ``kind`` "train" or "test" selects independent random streams, so a test recording with
    the same seed never repeats the training one. ``twin_overrides`` replace preset fields
    (``TwinParams``), e.g. a rougher sensor drift; the file's provenance records the twin's
    parameters either way. Same arguments, same bytes.
    """
    preset_params(material)  # a shipped preset or a preset file; ValueError names it
    if not (math.isfinite(duration_s) and duration_s >= 1.0):
        raise ValueError(f"duration_s must be a finite duration >= 1 s, got {duration_s!r}")
    if int(seed) != seed or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if not (math.isfinite(sample_rate_hz) and sample_rate_hz > 0):
        raise ValueError(f"sample_rate_hz must be > 0, got {sample_rate_hz!r}")
    if not (math.isfinite(camera_fps) and 0 < camera_fps <= sample_rate_hz):
        raise ValueError(f"camera_fps must be in (0, sample_rate_hz], got {camera_fps!r}")
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    stream = KINDS.index(kind)
    rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(2, stream)))
    command, _speed = random_command(duration_s, sample_rate_hz, rng)
    twin = Twin.from_preset(material, seed=int(seed), **dict(twin_overrides or {}))
    return labelled_dataset(
        twin,
        command,
        sample_rate_hz,
        camera_fps=camera_fps,
        trial_index=stream,
        provenance={
            "generator": "drivers.sim.dataset.make_training_dataset",
            "kind": kind,
            "material": material,
            "seed": int(seed),
            "duration_s": float(duration_s),
            "recipe": {
                "amplitude_range_deg": list(AMPLITUDE_RANGE_DEG),
                "speed_range_rpm": list(SPEED_RANGE_RPM),
                "speed_knot_spacing_s": SPEED_KNOT_SPACING_S,
            },
            "twin_params": asdict(twin.params),
            "youngs_modulus_pa": twin.youngs_modulus_pa,
            "software_version": _software_version(),
        },
    )
