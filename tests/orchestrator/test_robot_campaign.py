"""The robot in campaigns: the shipped robot campaigns pass ``tentacle check``, a file that
disagrees with its rig is refused, and the free-swim campaign finds the fastest setting.

Independent truths: the robot twin's own body speed (``drivers.sim.robot.RobotTwin`` played
directly, tests/testing/robot_truth.py: no rig, no position channel, no campaign code) on a
dense sweep of the campaign's (f, A) box; the database read with Python's ``sqlite3``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from drivers.sim.robot import RobotTwin
from tests.testing.campaign import rows, write_campaign
from tests.testing.cli import run
from tests.testing.robot_truth import dense_sweep, true_speed

ROOT = Path(__file__).resolve().parents[2]
FREE = ROOT / "campaigns" / "robot-free-swim.yaml"
STATIC = ROOT / "campaigns" / "robot-static-sweep.yaml"
ROBOT = {"configuration": "free"}
SWIM = {"metric": "swim_speed", "direction": "maximize"}
LONG = {"warmup_cycles": 2, "measured_cycles": 20}


@pytest.mark.parametrize("path", [FREE, STATIC], ids=lambda p: p.name)
def test_the_shipped_robot_campaigns_pass_check(
    capsys: pytest.CaptureFixture[str], path: Path
) -> None:
    code, out, err = run(capsys, "check", str(path), "--json")
    assert code == 0, err
    report = json.loads(out)
    assert report["valid"] and report["port"].endswith(("robot=free", "robot=static"))
    # The controller's offset A/2 at the lowest setting, as the trial will play it.
    plan = " ".join(report["trial_plan_at_lowest_setting"])
    low = report["amplitude_deg"][0]
    assert f"{low:g} deg, offset {low / 2:g} deg" in plan


@pytest.mark.parametrize(
    ("port", "sections", "says"),
    [
        # swim_speed of the tank: no position channel to read it from.
        ("", {"objective": SWIM, "protocol": LONG}, "swim_speed needs the free robot"),
        # swim_speed of the robot on its rod.
        (
            "&robot=static",
            {"objective": SWIM, "protocol": LONG, "robot": {"configuration": "static"}},
            "robot.configuration: static",
        ),
        # A robot: section on the tank's port, and a robot port without the section.
        ("", {"robot": ROBOT}, "is the tank (add robot=free to the URL)"),
        ("&robot=free", {}, "has no robot: section"),
        ("&robot=static", {"robot": ROBOT}, "says robot=static"),
        ("&robot=free", {"robot": {**ROBOT, "tentacles": 4}}, "the simulated robot has 3"),
        # Too few steady cycles at the highest frequency to take a slope over.
        ("&robot=free", {"robot": ROBOT, "objective": SWIM}, "protocol.measured_cycles"),
        # The robot's offset is the controller's.
        ("&robot=free", {"robot": ROBOT, "protocol": {"offset_deg": 5}}, "protocol.offset_deg"),
    ],
)
def test_a_robot_file_that_disagrees_is_refused_naming_what(
    capsys: pytest.CaptureFixture[str],
    tmp_path: Path,
    port: str,
    sections: dict[str, object],
    says: str,
) -> None:
    path = write_campaign(tmp_path, query=port, **sections)
    code, out, err = run(capsys, "check", str(path))
    assert code == 2, out
    assert says in " ".join(err.split()) and "Traceback" not in err
    assert not (tmp_path / "r.db").exists()


@pytest.mark.slow
def test_the_free_swim_campaign_finds_the_fastest_setting_in_20_trials(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    db = tmp_path / "robot.db"
    code, _out, err = run(capsys, "run", str(FREE), "--db", f"sqlite:///{db}")
    assert code == 0, err
    done = [r for r in rows(db) if r["status"] == "completed"]
    assert len(done) == 20
    robot = RobotTwin(seed=1)
    # Each trial's measured speed (the position channel's slope) is the body's own speed
    # (measured: within 0.29 % at every trial of optimiser seeds 0, 1 and 2).
    for r in done:
        truth = true_speed(robot, float(r["frequency_hz"]), float(r["amplitude_deg"]))
        assert float(r["swim_speed_m_s"]) == pytest.approx(truth, rel=0.01), r
        assert float(r["offset_deg"]) == pytest.approx(float(r["amplitude_deg"]) / 2)
    # The truth: a dense sweep of the twin over the campaign's box under its 600 deg/s.
    sweep = dense_sweep(robot, np.arange(1.0, 7.01, 0.25), np.arange(10.0, 30.01, 2.5), 600.0)
    f_best, a_best, v_best = max(sweep, key=lambda p: p[2])
    top = max(done, key=lambda r: float(r["objective"]))
    found = true_speed(robot, float(top["frequency_hz"]), float(top["amplitude_deg"]))
    # Measured: 99.3 % of the sweep's best (optimiser seed 0, this file), 98.8 % and 98.9 %
    # (seeds 1 and 2).
    assert found >= 0.98 * v_best, (top, (f_best, a_best, v_best), found)


@pytest.mark.parametrize(
    ("robot", "servos", "capabilities", "says"),
    [
        (None, 1, 0, None),  # the tank on the tank's board
        (None, 3, 0x10, "drives 3 servos (a robot), but the file has no robot: section"),
        ({"configuration": "free"}, 3, 0x10, None),
        ({"configuration": "free"}, 1, 0x10, "robot.tentacles is 3, but the rig drives 1"),
        ({"configuration": "free"}, 3, 0, "has no position channel"),
        ({"configuration": "static"}, 3, 0, None),  # on the rod nothing is read from it
    ],
)
def test_a_rig_whose_identify_disagrees_with_the_robot_section_is_named(
    tmp_path: Path,
    robot: dict[str, object] | None,
    servos: int,
    capabilities: int,
    says: str | None,
) -> None:
    """What a real rig's IDENTIFY reply says (servos, the position capability 0x10 of
    docs/protocol.md) against the file: what ``check --rig`` and ``run`` refuse."""
    from drivers.protocol import Identity
    from orchestrator.config import load_campaign
    from orchestrator.config.robot_checks import identity_problem

    port = "/dev/ttyACM0"
    path = write_campaign(tmp_path, rig={"port": port}, **({"robot": robot} if robot else {}))
    config = load_campaign(path, check_files=False)
    ident = Identity(2, 12, 1500, ("p1", "p2", "p3"), "tentacle-fw 2.0", capabilities, servos)
    problem = identity_problem(config, ident)
    assert problem is None if says is None else says in (problem or ""), problem
