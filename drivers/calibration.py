"""Unit conversion between what the microcontroller sends (counts) and SI units.

One place for the transfer functions so the serial driver (counts -> units) and the
simulated firmware's sensor models (units -> counts) cannot disagree.

- MPXH6115A absolute pressure sensor (datasheet): ``Vout = Vs * (0.009 * P_kPa - 0.095)``,
  read by an ADC of ``adc_bits`` referenced to ``vref``.
- Load cell through an HX711-style 24-bit amplifier: ``counts = offset + F_N * counts_per_newton``;
  ``tare`` measures ``offset`` at rest.
- Servo position in counts of a 4096-per-revolution encoder centred at 2048 (Dynamixel-like).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray


def _finite(name: str, value: ArrayLike) -> NDArray[np.float64]:
    """``value`` as floats; ValueError for NaN or inf (a cast would give garbage counts)."""
    x = np.asarray(value, dtype=np.float64)
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{name}: must be finite to convert to counts")
    return x


@dataclass(frozen=True)
class PressureCalibration:
    supply_v: float = 5.0
    vref_v: float = 5.0
    adc_bits: int = 12
    # Datasheet transfer function coefficients (kPa^-1 and dimensionless).
    sensitivity_per_kpa: float = 0.009
    offset_fraction: float = -0.095

    @property
    def full_scale_counts(self) -> int:
        return (1 << self.adc_bits) - 1

    def to_kpa(self, counts: ArrayLike) -> NDArray[np.float64]:
        v = np.asarray(counts, dtype=np.float64) * self.vref_v / self.full_scale_counts
        return (v / self.supply_v - self.offset_fraction) / self.sensitivity_per_kpa

    def to_counts(self, kpa: ArrayLike) -> NDArray[np.int32]:
        """What the ADC would read (rounded and clipped to the converter's range)."""
        kpa = _finite("kpa", kpa)
        v = self.supply_v * (self.sensitivity_per_kpa * kpa + self.offset_fraction)
        counts = np.rint(v / self.vref_v * self.full_scale_counts)
        return np.clip(counts, 0, self.full_scale_counts).astype(np.int32)

    @property
    def kpa_per_count(self) -> float:
        return self.vref_v / self.full_scale_counts / self.supply_v / self.sensitivity_per_kpa


@dataclass(frozen=True)
class LoadCellCalibration:
    # 1 kg cell, HX711 at gain 128: about 2 mV/V * 5 V full scale over 2^23 counts per 20 mV.
    counts_per_newton: float = 42_760.0
    offset_counts: float = 0.0  # set by tare

    def to_newton(self, counts: ArrayLike) -> NDArray[np.float64]:
        return (np.asarray(counts, dtype=np.float64) - self.offset_counts) / self.counts_per_newton

    def to_counts(self, newton: ArrayLike, offset_counts: float) -> NDArray[np.int32]:
        counts = np.rint(offset_counts + _finite("newton", newton) * self.counts_per_newton)
        return np.clip(counts, -(1 << 23), (1 << 23) - 1).astype(np.int32)

    def tared(self, offset_counts: float) -> LoadCellCalibration:
        return LoadCellCalibration(self.counts_per_newton, float(offset_counts))

    def with_scale(self, counts_per_newton: float) -> LoadCellCalibration:
        if not (math.isfinite(counts_per_newton) and counts_per_newton > 0):
            raise ValueError(f"counts_per_newton must be finite and > 0, got {counts_per_newton!r}")
        return LoadCellCalibration(float(counts_per_newton), self.offset_counts)


@dataclass(frozen=True)
class ServoCalibration:
    counts_per_rev: int = 4096
    center_counts: int = 2048

    def to_rad(self, counts: ArrayLike) -> NDArray[np.float64]:
        c = np.asarray(counts, dtype=np.float64) - self.center_counts
        return c * (2.0 * math.pi / self.counts_per_rev)

    def to_counts(self, rad: ArrayLike) -> NDArray[np.int32]:
        c = (
            np.rint(_finite("rad", rad) * self.counts_per_rev / (2.0 * math.pi))
            + self.center_counts
        )
        return np.clip(c, 0, self.counts_per_rev - 1).astype(np.int32)


@dataclass(frozen=True)
class RigCalibration:
    pressure: PressureCalibration = PressureCalibration()
    load: LoadCellCalibration = LoadCellCalibration()
    servo: ServoCalibration = ServoCalibration()

    def with_adc_bits(self, adc_bits: int) -> RigCalibration:
        """The same calibration for an ADC of ``adc_bits`` (the width the device reports)."""
        return replace(self, pressure=replace(self.pressure, adc_bits=int(adc_bits)))
