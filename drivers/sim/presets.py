"""Parameters of the digital twin and the two calibrated presets (Dragon Skin, Ecoflex).

Every number is SI and physical: geometry from the paper (220 mm long, 24 mm root diameter),
densities from the silicone datasheets, fluid coefficients from textbook cylinder values, the
servo's limits from the paper's remark that 30 deg could not be run above 5 Hz. The Young's
modulus is not a parameter: the twin solves for the modulus that puts the first bending mode
in air at ``f0_hz`` (the paper's measured natural frequency), so the stiffness is calibrated,
not guessed. How the remaining free numbers were chosen is in docs/twin-calibration.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

AIR_DENSITY_KG_M3 = 1.204  # 20 C, sea level
WATER_DENSITY_KG_M3 = 998.0  # 20 C


@dataclass(frozen=True)
class TwinParams:
    """Everything that defines a twin. Frozen and hashable: derived matrices are cached on it."""

    material: str
    f0_hz: float  # first bending frequency in air (the stiffness is solved from it)
    length_m: float = 0.22
    root_diameter_m: float = 0.024
    tip_diameter_m: float = 0.004  # calibrated (docs/twin-calibration.md): a 6:1 taper
    density_kg_m3: float = 1070.0
    damping_ratio: float = 0.03  # material damping ratio of the bare structure's modes
    damping_model: str = "modal"  # "modal" (same ratio every mode) or "kelvin-voigt"
    n_links: int = 12
    root_stiffness_factor: float = 1.0  # clamp joint's stiffness vs the solid section's
    # the fluid
    fluid_density_kg_m3: float = WATER_DENSITY_KG_M3
    # Normal drag of a cylinder in oscillatory flow: Sarpkaya's data give 1.5..3 at the
    # Keulegan-Carpenter numbers the tentacle works at; calibrated to 3.0.
    drag_coefficient: float = 3.0
    added_mass_coefficient: float = 1.0  # potential flow about a circular cylinder
    friction_coefficient: float = 0.01  # tangential skin friction
    # the servo (a position servo with a speed and an acceleration limit)
    servo_max_speed_rad_s: float = 10.5  # ~100 RPM: 4*A*f = 10.5 rad/s at A = 30 deg, f = 5 Hz
    servo_max_accel_rad_s2: float = 2500.0
    servo_gain_per_s: float = 250.0  # proportional position loop: speed = gain * error
    # the pressure sensing (voids at the root, tubing, MPXH6115A, ADC)
    atmospheric_kpa: float = 101.3
    pressure_gain_kpa: float = 40.0  # kPa per unit fractional void-volume change (collar + gas)
    void_radius_m: float = 0.006  # distance of the voids from the axis
    tubing_time_constant_s: float = 0.015
    pressure_noise_kpa: float = 0.03
    pressure_drift_kpa: float = 0.15  # std of the slow offset drift
    pressure_drift_time_s: float = 180.0
    # Thermal lag on the drift (sensors.offset_drift): smooth below ~30 s, as a temperature
    # drift of gas sealed in silicone is; 0 gives a bare OU process, rough at every scale.
    pressure_drift_smoothing_s: float = 30.0
    out_of_plane_fraction: float = 0.1  # std of out-of-plane vs in-plane root curvature
    out_of_plane_curvature_per_m: float = 0.05  # std of the out-of-plane wobble at rest
    # the load cell
    load_noise_n: float = 0.02
    load_offset_counts: float = 15_000.0  # untared zero of the amplifier, counts

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float) and not math.isfinite(value):
                raise ValueError(f"TwinParams.{f.name} must be finite, got {value!r}")
        positive = (
            "f0_hz",
            "length_m",
            "root_diameter_m",
            "tip_diameter_m",
            "density_kg_m3",
            "fluid_density_kg_m3",
            "servo_max_speed_rad_s",
            "servo_max_accel_rad_s2",
            "servo_gain_per_s",
            "atmospheric_kpa",
            "tubing_time_constant_s",
            "pressure_drift_time_s",
            "void_radius_m",
            "root_stiffness_factor",
        )
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"TwinParams.{name} must be > 0, got {getattr(self, name)!r}")
        non_negative = (
            "damping_ratio",
            "drag_coefficient",
            "added_mass_coefficient",
            "friction_coefficient",
            "pressure_noise_kpa",
            "pressure_drift_kpa",
            "pressure_drift_smoothing_s",
            "out_of_plane_curvature_per_m",
            "out_of_plane_fraction",
            "load_noise_n",
        )
        for name in non_negative:
            if getattr(self, name) < 0:
                raise ValueError(f"TwinParams.{name} must be >= 0, got {getattr(self, name)!r}")
        if self.tip_diameter_m > self.root_diameter_m:
            raise ValueError("TwinParams.tip_diameter_m must not exceed root_diameter_m (a taper)")
        if self.damping_model not in ("modal", "kelvin-voigt"):
            raise ValueError(
                "TwinParams.damping_model must be 'modal' or 'kelvin-voigt', "
                f"got {self.damping_model!r}"
            )
        if self.n_links < 4:
            raise ValueError(f"TwinParams.n_links must be >= 4, got {self.n_links!r}")


PRESETS: dict[str, TwinParams] = {
    "dragonskin": TwinParams(material="dragonskin", f0_hz=3.2),
    "ecoflex": TwinParams(material="ecoflex", f0_hz=2.7, density_kg_m3=1070.0),
}
