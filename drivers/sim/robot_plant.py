"""The robot as the simulated firmware's plant: ``sim://dragonskin?robot=free``.

What the robot's board streams: the sensorised tentacle's pressures (the same sensors as the
tank's, through :meth:`drivers.sim.twin.Twin.sensor_streams`), its servo's angle, the load
cell (on the rod it reads the three tentacles' axial force; swimming free, the sensorised
tentacle's own), and the position channel (protocol v2): the body's distance along its guide
from where the wave began, in counts of ``POSITION_M_PER_COUNT`` (a string encoder of 0.1 mm
per count, assumed). The board drives ``servos`` outputs with the same wave.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from drivers import protocol as p
from drivers.recording import GroundTruth
from drivers.sim.robot import CONFIGURATIONS, RobotTwin
from drivers.waveform import Waveform

POSITION_M_PER_COUNT = 1e-4


@dataclass(frozen=True)
class RobotPlantRun:
    """One wave on the robot as the firmware reads it (drivers/sim/plant_types.PlantRun)."""

    t_s: NDArray[np.float64]
    commanded_angle_rad: NDArray[np.float64]
    servo_angle_rad: NDArray[np.float64]
    pressure_counts: NDArray[np.int32]
    load_counts: NDArray[np.int32]
    position_counts: NDArray[np.int32]
    position_m: NDArray[np.float64]
    truth: GroundTruth | None


class RobotPlant:
    """The robot twin behind the simulated firmware, in one configuration."""

    def __init__(self, robot: RobotTwin, configuration: str) -> None:
        if configuration not in CONFIGURATIONS:
            raise ValueError(f"robot configuration {configuration!r}: choose from {CONFIGURATIONS}")
        self.robot, self.configuration = robot, configuration
        self.servos = robot.params.tentacles
        self.capabilities = int(p.Capability.POSITION)

    def run_waveform(
        self, waveform: Waveform, sample_rate_hz: float = 1000.0, trial_index: int = 0
    ) -> RobotPlantRun:
        n = max(2, round(waveform.duration_s * sample_rate_hz))
        cmd = waveform.angle(np.arange(n) / sample_rate_hz)
        run = self.robot.play(cmd, self.configuration, sample_rate_hz)
        twin = self.robot.twin
        tentacles = self.robot.params.tentacles if self.configuration == "static" else 1
        on_body = run.thrust_n * tentacles
        _kpa, pressure, load, _theta = twin.sensor_streams(
            run.servo_angle_rad, run.phi, on_body, sample_rate_hz, trial_index
        )
        truth = twin.ground_truth(run.t_s, run.servo_angle_rad, run.phi, run.thrust_n, waveform)
        counts = np.rint(run.position_m / POSITION_M_PER_COUNT).astype(np.int32)
        return RobotPlantRun(
            t_s=run.t_s,
            commanded_angle_rad=cmd,
            servo_angle_rad=run.servo_angle_rad,
            pressure_counts=pressure,
            load_counts=load,
            position_counts=counts,
            position_m=run.position_m,
            truth=truth,
        )
