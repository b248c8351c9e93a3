"""The robot on the compiled firmware: a free-swim campaign on ``simavr://dragonskin?robot=free``
(the firmware's robot build under libsimavr, the robot's plant stepped against its three
servo pins and fed back on its position input) finds the fastest setting in 20 trials; a
robot file whose simavr port disagrees is refused, naming the field.

Independent truths: the robot twin (``drivers.sim.robot.RobotTwin``) played directly, as the
board starts a trial, from the servo parked at neutral (tests/testing/robot_truth.py
``parked_speed``: no firmware, no rig, no campaign code), swept over the campaign's box; the
database read with Python's ``sqlite3``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from drivers.sim.robot import RobotTwin
from tests.testing.campaign import rows, write_campaign
from tests.testing.cli import run
from tests.testing.cosim import require_simavr
from tests.testing.robot_truth import parked_best, parked_speed

PORT = "simavr://dragonskin?seed=1&robot=free"
ROBOT = {"configuration": "free", "offset_fraction": 0.5, "servo_max_speed_deg_s": 600}
BOX = (3.0, 7.0, 10.0, 30.0)  # f in Hz, A in deg: the parked twin's best (3.9 Hz, 30 deg) inside
# Short waves: no warm-up and 9 cycles (1.3 s at 7 Hz, the estimator's 1 s at least), the
# slope taken from 0.5 s on (from the park the fast settings are at their speed by then; the
# slowest, 10 deg, read up to 2 % low), no settle and no rest (the plant puts the body back at
# each PARK and starts each wave at rest, as a lab and the twin do).
FREE_SWIM: dict[str, Any] = {
    "rig": {
        "port": PORT,
        "sample_rate_hz": 1000,
        "limits": {"max_amplitude_deg": 35, "max_frequency_hz": 8, "max_speed_deg_s": 720},
    },
    "robot": {**ROBOT, "accelerate_s": 0.5},
    "search_space": {
        "frequency": {"min": BOX[0], "max": BOX[1], "unit": "hz"},
        "amplitude_deg": {"min": BOX[2], "max": BOX[3]},
    },
    "objective": {"metric": "swim_speed", "direction": "maximize"},
    "optimiser": {
        "acquisition": "ei_plus",
        "exploration_ratio": 0.8,
        "initial_design": 4,
        "seed": 0,
    },
    "protocol": {
        "tare": True,
        "settle_s": 0,
        "warmup_cycles": 0,
        "measured_cycles": 9,
        "rest_s": 0,
    },
    "estimator": {"checkpoint": "dragonskin-affine"},
    "budget": {"max_trials": 20},
    "failure_budget": {"max_consecutive": 3, "max_total": 5, "retries": 1},
}
# Each trial's measured speed (the firmware's position channel, its slope) against the parked
# twin's: measured -2.3 % .. +0.3 % (optimiser seeds 0 and 1). Low: the slowest settings still
# accelerating at 0.5 s, and the position's 1.95 mm counts over a short window (7 Hz, 10 deg:
# 0.7 s, 15 counts); the servo getting a new goal only every 3 ms frame (about -0.5 %).
TRIAL_LOW, TRIAL_HIGH = -0.04, 0.01
# One trial in a full-suite run read -4.1 % at (3.96 Hz, 29 deg) where its neighbours read
# -0.2 %. The likely cause (not traced for that trial): simavr's timer model puts a spurious
# 2-4 us pulse on D9 in about one wave in twelve (docs/firmware.md, section 7; measured by
# tests/drivers/sim/test_firmware_shapes.py), a jerk of the servo that silicon does not make.
# So one trial of the 20 may fall outside the band, down to -8 %.
OUTLIERS, OUTLIER_LOW = 1, -0.08
# The found setting against the swept best: the optimiser's 2 % in 20 trials (as on the twin,
# tests/orchestrator/test_robot_campaign.py) and 1 % for the measurement near the best (its
# trials there read -0.5 % .. +0.3 % of the truth: one can pass another by about 1 %).
# Measured: 98.4 % and 99.4 % (seed 0), 99.0 % (seed 1); the test 90 s at load 3 (2 cores).
FOUND_FRACTION = 1 - 0.02 - 0.01


@pytest.mark.parametrize(
    ("port", "robot", "says"),
    [
        # The tank's firmware with a robot: section.
        ("simavr://dragonskin?seed=1", ROBOT, "is the tank's firmware"),
        # The robot build without the section, in the other configuration, with 4 tentacles.
        (PORT, None, "has no robot: section"),
        ("simavr://dragonskin?seed=1&robot=static", ROBOT, "says robot=static"),
        (PORT, {**ROBOT, "tentacles": 4}, "the simulated robot has 3"),
    ],
)
def test_a_simavr_robot_file_that_disagrees_is_refused_naming_what(
    capsys: pytest.CaptureFixture[str],
    tmp_path: Path,
    port: str,
    robot: dict[str, object] | None,
    says: str,
) -> None:
    sections: dict[str, Any] = {**FREE_SWIM, "rig": {**FREE_SWIM["rig"], "port": port}}
    sections["robot"] = robot
    if robot is None:
        sections["objective"] = {"metric": "twi", "direction": "maximize"}
    path = write_campaign(tmp_path, **sections)
    code, out, err = run(capsys, "check", str(path))
    assert code == 2, out
    text = " ".join(err.split())
    assert says in text and "Traceback" not in err
    assert ("robot.configuration" in text) or ("rig.port" in text) or ("robot.tentacles" in text)


def test_the_free_swim_file_on_the_firmware_passes_check(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    code, out, err = run(capsys, "check", str(write_campaign(tmp_path, **FREE_SWIM)), "--json")
    assert code == 0, err
    assert json.loads(out)["port"] == PORT


@pytest.mark.slow
def test_the_free_swim_campaign_on_the_firmware_finds_the_fastest_setting_in_20_trials(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    require_simavr()
    path = write_campaign(tmp_path, **FREE_SWIM)
    db = tmp_path / "robot.db"
    code, _out, err = run(capsys, "run", str(path), "--db", f"sqlite:///{db}")
    assert code == 0, err
    done = [r for r in rows(db) if r["status"] == "completed"]
    assert len(done) == 20
    robot = RobotTwin(seed=1)
    errors = []
    for r in done:
        truth = parked_speed(robot, float(r["frequency_hz"]), float(r["amplitude_deg"]))
        errors.append(float(r["swim_speed_m_s"]) / truth - 1)
        assert float(r["offset_deg"]) == pytest.approx(float(r["amplitude_deg"]) / 2)
    print(f"trial speed against the parked twin: {min(errors):+.2%} .. {max(errors):+.2%}")
    outside = [e for e in errors if not TRIAL_LOW <= e <= TRIAL_HIGH]
    assert len(outside) <= OUTLIERS and min(errors) >= OUTLIER_LOW, outside
    assert max(errors) <= TRIAL_HIGH
    f_best, a_best, v_best = parked_best(robot, BOX, 600.0)
    top = max(done, key=lambda r: float(r["objective"]))
    found = parked_speed(robot, float(top["frequency_hz"]), float(top["amplitude_deg"]))
    print(f"found {found / v_best:.2%} of the best ({f_best:g} Hz, {a_best:g} deg, {v_best:.4f})")
    assert found >= FOUND_FRACTION * v_best, (top, (f_best, a_best, v_best), found)
