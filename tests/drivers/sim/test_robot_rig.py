"""The robot as a rig: ``sim://dragonskin?robot=free`` streams the body's position (issue 30).

The truth is the robot twin itself, run in the test on the same command: the position
channel the driver decodes is the twin's body position to the encoder's count, and the
device says what it has (the position channel, three servos).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers import protocol as p
from drivers.rig import SerialRig
from drivers.sim.robot import RobotTwin
from drivers.sim.robot_plant import POSITION_M_PER_COUNT
from drivers.waveform import Waveform


def _wave() -> Waveform:
    amplitude = math.radians(20)
    return Waveform(5.0, amplitude, amplitude / 2, warmup_cycles=2, measured_cycles=8)


def test_the_free_robot_streams_its_body_position_to_the_count() -> None:
    wave = _wave()
    with SerialRig("sim://dragonskin?robot=free&seed=1") as rig:
        assert rig.identity is not None
        assert rig.identity.capabilities & p.Capability.POSITION and rig.identity.servos == 3
        rig.tare()
        rec = rig.run(wave, trial_index=4)
    assert rec.quality.valid, rec.quality.reasons
    assert rec.position_counts is not None
    n = rec.t_s.size
    truth = RobotTwin(seed=1).play(wave.angle(np.arange(n) / 1000.0), "free", 1000.0)
    want = np.rint(truth.position_m / POSITION_M_PER_COUNT)
    np.testing.assert_array_equal(rec.position_counts, want)
    moved_m = (rec.position_counts[-1] - rec.position_counts[0]) * POSITION_M_PER_COUNT
    assert moved_m > 0.05  # 2 s at 5 Hz, 20 deg: several centimetres ahead


def test_on_the_rod_the_body_stays_put_and_a_tank_has_no_position() -> None:
    with SerialRig("sim://dragonskin?robot=static&seed=1") as rig:
        rig.tare()
        rec = rig.run(_wave(), trial_index=1)
    assert rec.position_counts is not None and not rec.position_counts.any()
    with SerialRig("sim://dragonskin?seed=1") as rig:
        rig.tare()
        assert rig.run(_wave(), trial_index=1).position_counts is None


@pytest.mark.parametrize("bad", ["robot=swimming", "robot="])
def test_a_bad_robot_option_names_the_choices(bad: str) -> None:
    from drivers.sim.protocol_sim import parse_sim_url

    with pytest.raises(ValueError, match="static, free"):
        parse_sim_url(f"sim://dragonskin?{bad}")
