"""The campaign file's ``robot:`` section: the three-tentacle swimming robot instead of the tank.

Absent, the campaign is the tank's, as it always was (the section is left out of the dump,
so a file without it keeps its config hash). Present, every trial plays the wave on the
robot's tentacles with the controller's offset (the paper's "offset A/2": the wave's centre
shifted by ``offset_fraction`` of its amplitude, drivers/sim/robot.py), within the robot
servos' own speed limit, and the free robot's swimming speed (``swim_speed``) is scored from
the rig's position channel (estimators/swim.py says which part of the trial is steady).
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from orchestrator.config.schema import ConfigModel


class RobotConfig(ConfigModel):
    # static: the body on a rod (no swimming speed); free: along its guiding strings.
    configuration: Literal["static", "free"]
    # Tentacles on the one controller; the rig's IDENTIFY must report as many servos.
    tentacles: int = Field(default=3, ge=1, le=8)
    # The wave's centre as a fraction of its amplitude: 0.5 is the paper's "offset A/2".
    offset_fraction: float = Field(default=0.5, ge=0, le=1)
    # The robot's servos: 30 deg is not reachable beyond 5 Hz, 4 * 30 deg * 5 Hz = 600 deg/s.
    # The campaign's speed limit is the lower of this and rig.limits.max_speed_deg_s.
    servo_max_speed_deg_s: float = Field(default=600.0, gt=0, le=20000)
    # The position channel's scale (a string encoder of 0.1 mm per count, as the simulator's).
    position_mm_per_count: float = Field(default=0.1, gt=0, le=1000)
    # The swimming speed is taken over whole measured cycles this long after the wave starts.
    accelerate_s: float = Field(default=2.0, ge=0, le=600)

    def offset_deg(self, amplitude_deg: float) -> float:
        """The controller's offset at an amplitude (deg)."""
        return self.offset_fraction * amplitude_deg

    @property
    def position_m_per_count(self) -> float:
        return self.position_mm_per_count / 1000.0
