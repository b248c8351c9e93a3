"""The free robot's trial scores: the sensorised tentacle's, and its swimming speed.

The speed is the slope of the rig's position channel (counts times ``robot.position_mm_per
_count``) against the device's time over the steady part of the trial (estimators/swim.py
says which part and why). A tank campaign, or the robot on its rod, keeps the tentacle's
scores as they are.
"""

from __future__ import annotations

from dataclasses import asdict
from typing import TYPE_CHECKING

import numpy as np

from estimators.swim import SwimScores, swim_speed

if TYPE_CHECKING:
    from drivers.recording import Recording
    from estimators.types import Scores
    from orchestrator.config import CampaignConfig


def with_swim_speed(config: CampaignConfig, recording: Recording, scores: Scores) -> Scores:
    """``scores`` with the swimming speed of a free robot's trial (unchanged otherwise).

    Raises:
        ValueError: the recording has no position channel, or too short a steady part.
    """
    robot = config.robot
    if robot is None or robot.configuration != "free":
        return scores
    counts = recording.position_counts
    if counts is None:
        raise ValueError(
            "the recording carries no position channel: the rig cannot measure swim_speed"
        )
    w = recording.waveform
    position_m = np.asarray(counts, dtype=np.float64) * robot.position_m_per_count
    speed, start_s, cycles = swim_speed(
        recording.t_s,
        position_m,
        w.frequency_hz,
        w.warmup_cycles,
        w.measured_cycles,
        robot.accelerate_s,
    )
    return SwimScores(
        **asdict(scores), swim_speed_m_s=speed, swim_start_s=start_s, swim_cycles=cycles
    )
