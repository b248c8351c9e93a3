"""What the simulated firmware needs of its plant (drivers/sim/firmware.py): a run of a
waveform, read-only. ``drivers.sim.twin.Twin`` is the plant of ``sim://`` ports.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from drivers.recording import GroundTruth
from drivers.waveform import Waveform


class PlantRun(Protocol):
    """One run of the plant as the firmware reads it (read-only: the twin's run is frozen)."""

    @property
    def t_s(self) -> NDArray[np.float64]: ...
    @property
    def commanded_angle_rad(self) -> NDArray[np.float64]: ...
    @property
    def servo_angle_rad(self) -> NDArray[np.float64]: ...
    @property
    def pressure_counts(self) -> NDArray[np.int32]: ...
    @property
    def load_counts(self) -> NDArray[np.int32]: ...
    @property
    def truth(self) -> GroundTruth | None: ...


class Plant(Protocol):
    """What the firmware needs of the twin (drivers.sim.twin.Twin)."""

    def run_waveform(
        self, waveform: Waveform, sample_rate_hz: float = ..., trial_index: int = ...
    ) -> PlantRun: ...
