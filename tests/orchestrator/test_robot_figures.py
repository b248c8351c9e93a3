"""The robot's figures from ``results plot``: the paper's Fig. 6 (the robot on its rod: the
tip deflection from the sensors against the camera's, 1 to 7 Hz at 20 deg) and Fig. 7 (the
robot swimming free: tip deflection, speed and distance in 15 s against frequency, one line
per amplitude, 30 deg stopping at the servo limit), and ``check``'s speed-limit line naming
the robot's limit.

The campaigns are the shipped sweeps on the twin, run as shipped: robot-static-sweep.yaml and
robot-free-sweep.yaml (``acquisition: grid``, 20 deg at 1 to 7 Hz, 30 deg at every whole
frequency the servos can play: checked against the closed form). Independent truths: the
trials read back from the database with Python's ``sqlite3`` (``tests/testing/campaign.rows``);
closed forms (the servo limit's frequency ``max_speed / (4 A)``, the sensor's curve mapped min
to min and max to max onto the camera's range, the distance ``speed x 15 s``, the relative
error); the PNG's own header and the PDF's MediaBox for the journal widths; docs/figures.md for
the axis labels.
"""

from __future__ import annotations

import math
import re
import struct
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.testing.campaign import rows, shipped_yaml, write_campaign
from tests.testing.cli import finished, run, tentacle
from tests.testing.figure_data import drawn

ROOT = Path(__file__).resolve().parents[2]
STATIC = ROOT / "campaigns" / "robot-static-sweep.yaml"
SHIPPED = {
    "robot-static-sweep": STATIC,
    "robot-free-sweep": ROOT / "campaigns" / "robot-free-sweep.yaml",
}
SERVO_DEG_S = 600.0  # robot.servo_max_speed_deg_s of the shipped robot files
# The paper's Fig. 7 sweep: the whole frequencies 1 to 7 Hz the servos play at 20 and 30 deg
# (the rig's guard refuses a setting on the limit too: 4 * 30 deg * 5 Hz = 600 deg/s).
PAPER_GRID = [
    (float(f), float(a)) for a in (20, 30) for f in range(1, 8) if 4 * a * f < SERVO_DEG_S
]


@pytest.fixture(scope="module")
def dbs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The shipped static sweep and free sweep on the twin, run side by side."""
    folder = tmp_path_factory.mktemp("robot-figures")
    procs: dict[str, subprocess.Popen[str]] = {}
    for name, path in SHIPPED.items():
        db = f"sqlite:///{folder / name}.db"
        procs[name] = tentacle("run", str(path), "--db", db, cwd=folder)
    for name, proc in procs.items():
        code, _out, err = finished(proc)
        assert code == 0, (name, err)
    return {name: folder / f"{name}.db" for name in SHIPPED}


def completed(db: Path) -> list[dict[str, Any]]:
    return [r for r in rows(db) if r["status"] == "completed"]


def figure_of(db: Path, name: str, width_in: float = 7.2) -> Any:
    from orchestrator.config import config_from_stored
    from orchestrator.reports.figure_style import FigureOptions
    from orchestrator.reports.robot_figures import robot_figure
    from orchestrator.store import Store

    with Store.open(f"sqlite:///{db}", create=False) as store:
        record = store.get_campaign(name)
        assert record is not None
        config = config_from_stored(record.yaml_text, name)
        return robot_figure(store.trials(record.id), config, FigureOptions(width_in=width_in))


def points(fig: Any, gid: str) -> np.ndarray:
    """Every (x, y) the artists ``gid`` draw, sorted by x."""
    return np.array(sorted(p for artist in drawn(fig, gid) for p in artist))


def same(line: list[tuple[float, float]], expected: list[tuple[float, float]]) -> bool:
    """Whether a drawn line's points are ``expected``, in order (to 1e-12 relative)."""
    a, b = np.asarray(line), np.asarray(expected)
    return a.shape == b.shape and bool(np.allclose(a, b, rtol=1e-12, atol=0.0))


def close(fig: Any) -> None:
    from orchestrator.reports.figure_style import pyplot

    pyplot().close(fig)


def test_fig6_draws_the_sensor_against_the_stored_truth_1_to_7_hz_at_20_deg(
    dbs: dict[str, Path],
) -> None:
    done = completed(dbs["robot-static-sweep"])
    assert [(r["frequency_hz"], r["amplitude_deg"]) for r in done] == [
        (float(f), 20.0) for f in range(1, 8)
    ]
    sensor = [(r["frequency_hz"], math.degrees(r["tip_deflection_rad"])) for r in done]
    camera = [(r["frequency_hz"], math.degrees(r["truth_tip_deflection_rad"])) for r in done]
    fig = figure_of(dbs["robot-static-sweep"], "robot-static-sweep")
    try:
        assert same(points(fig, "sensor").tolist(), sensor)
        assert same(points(fig, "camera").tolist(), camera)
        error = [(f, 100 * (s - c) / c) for (f, s), (_f, c) in zip(sensor, camera, strict=True)]
        assert np.allclose(points(fig, "error"), error, rtol=1e-9, atol=1e-12)
        # The sensor's curve on the camera's range: its ends where the camera's are.
        s_lo, s_hi = min(v for _f, v in sensor), max(v for _f, v in sensor)
        c_lo, c_hi = min(v for _f, v in camera), max(v for _f, v in camera)
        scaled = [(f, c_lo + (v - s_lo) * (c_hi - c_lo) / (s_hi - s_lo)) for f, v in sensor]
        assert np.allclose(points(fig, "scaled"), scaled, rtol=1e-9, atol=0.0)
        assert not drawn(fig, "servo-limit")  # 4 * 20 deg * 7 Hz = 560 deg/s: all played
    finally:
        close(fig)
    # The twin's estimator on the robot: within the paper's 8.6 % of the camera (measured:
    # at most 3.0 %, at 6 Hz), and the deflection levels off near 5 Hz as the paper's does.
    assert max(abs(e) for _f, e in error) < 8.6
    peak = max(camera, key=lambda p: p[1])[0]
    assert peak in (4.0, 5.0), camera


def test_fig7_draws_speed_and_distance_per_amplitude_and_30_deg_stops_at_the_servo_limit(
    dbs: dict[str, Path],
) -> None:
    done = completed(dbs["robot-free-sweep"])
    assert [(r["frequency_hz"], r["amplitude_deg"]) for r in done] == PAPER_GRID
    fig = figure_of(dbs["robot-free-sweep"], "robot-free-sweep")
    try:
        lines = {gid: drawn(fig, gid) for gid in ("sensor", "speed", "distance")}
        limits = drawn(fig, "servo-limit")
    finally:
        close(fig)
    for amplitude in (20.0, 30.0):
        mine = [r for r in done if r["amplitude_deg"] == amplitude]
        speed = [(r["frequency_hz"], 100 * r["swim_speed_m_s"]) for r in mine]
        want = {
            "sensor": [(r["frequency_hz"], math.degrees(r["tip_deflection_rad"])) for r in mine],
            "speed": speed,
            "distance": [(f, v * 15.0) for f, v in speed],
        }
        for gid, expected in want.items():
            # One line per amplitude, through exactly its stored trials in frequency order.
            assert [line for line in lines[gid] if same(line, expected)], (gid, amplitude)
    # The 30 deg line ends at 4 Hz; the limit's frequency 600 / (4 * 30) = 5 Hz is marked
    # on each of the three panels, and 20 deg (limit 7.5 Hz, beyond the space) is not cut.
    thirty = [line for line in lines["speed"] if len(line) == 4]
    assert thirty and thirty[0][-1][0] == 4.0
    assert len(limits) == 3
    for line in limits:
        assert [x for x, _y in line] == pytest.approx([SERVO_DEG_S / (4 * 30.0)] * 2, rel=1e-12)


def png_width(path: Path) -> int:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return int(struct.unpack(">I", data[16:20])[0])


def pdf_width_pt(path: Path) -> float:
    box = re.search(rb"/MediaBox\s*\[\s*0\s+0\s+([\d.]+)\s+([\d.]+)\s*\]", path.read_bytes())
    assert box is not None, path
    return float(box.group(1))


FIGURE_OF = {"robot-static-sweep": "fig6", "robot-free-sweep": "fig7"}


def test_results_plot_writes_fig6_of_the_static_and_fig7_of_the_free_robot(
    capsys: pytest.CaptureFixture[str], dbs: dict[str, Path], tmp_path: Path
) -> None:
    for name, figure in FIGURE_OF.items():
        out = tmp_path / name
        args = ("results", "plot", name, "--db", str(dbs[name]), "--out", str(out))
        code, _out, err = run(capsys, *args, "--width", "single", "--dpi", "100")
        assert code == 0, err
        other = ({"fig6", "fig7"} - {figure}).pop()
        assert f"{figure}.png" in err and not (out / f"{other}.png").exists()
        assert png_width(out / f"{figure}.png") == 350  # 3.5 in x 100 dpi: one column


@pytest.mark.parametrize(("width", "inches"), [("single", 3.5), ("double", 7.2)])
def test_fig6_and_fig7_files_have_the_journal_widths(
    dbs: dict[str, Path], tmp_path: Path, width: str, inches: float
) -> None:
    """The files as ``results plot`` saves them (``robot_figures.plot_robot``), measured."""
    from orchestrator.config import config_from_stored
    from orchestrator.reports.figure_style import figure_options
    from orchestrator.reports.robot_figures import plot_robot
    from orchestrator.store import Store

    for name, figure in FIGURE_OF.items():
        with Store.open(f"sqlite:///{dbs[name]}", create=False) as store:
            record = store.get_campaign(name)
            assert record is not None
            trials = store.trials(record.id)
        config = config_from_stored(record.yaml_text, name)
        for fmt in ("png", "pdf"):
            options = figure_options(fmt, 100, width)
            path = plot_robot(trials, config, tmp_path, options)
            assert path == tmp_path / f"{figure}.{fmt}"
        assert png_width(tmp_path / f"{figure}.png") == round(inches * 100)  # width x dpi
        assert pdf_width_pt(tmp_path / f"{figure}.pdf") == pytest.approx(inches * 72, abs=0.01)


def test_the_axis_labels_are_the_documented_ones(dbs: dict[str, Path]) -> None:
    doc = " ".join((ROOT / "docs" / "figures.md").read_text(encoding="utf-8").split())
    for db, name in (
        (dbs["robot-static-sweep"], "robot-static-sweep"),
        (dbs["robot-free-sweep"], "robot-free-sweep"),
    ):
        fig = figure_of(db, name)
        try:
            labels = {ax.get_xlabel() for ax in fig.axes} | {ax.get_ylabel() for ax in fig.axes}
        finally:
            close(fig)
        assert "frequency f (Hz)" in labels and "amplitude A (deg)" in labels
        for label in labels - {""}:
            assert f"`{label}`" in doc, label


def speed_line(err: str) -> str:
    text = " ".join(err.split())
    found = re.search(r"the speed limit 4\*A\*f <= ([\d.]+) deg/s \(([\w.]+)\)", text)
    assert found is not None, err
    return f"{found.group(1)} {found.group(2)}"


@pytest.mark.parametrize(
    ("robot", "rig_limit", "says"),
    [
        # The shipped robot: its servos' 600 deg/s under the rig's 720.
        ({"configuration": "free"}, 720, "600 robot.servo_max_speed_deg_s"),
        # Robot servos faster than the rig's guard: the rig's limit applies.
        (
            {"configuration": "free", "servo_max_speed_deg_s": 900},
            720,
            "720 rig.limits.max_speed_deg_s",
        ),
        (None, 720, "720 rig.limits.max_speed_deg_s"),  # the tank
    ],
)
def test_check_names_the_speed_limit_that_applies(
    capsys: pytest.CaptureFixture[str],
    tmp_path: Path,
    robot: dict[str, object] | None,
    rig_limit: float,
    says: str,
) -> None:
    query = "" if robot is None else "&robot=free"
    sections: dict[str, Any] = {"rig": {"limits": {"max_speed_deg_s": rig_limit}}}
    if robot is not None:
        sections |= {"robot": robot, "protocol": {"warmup_cycles": 2, "measured_cycles": 40}}
    path = write_campaign(tmp_path, query=query, **sections)
    code, _out, err = run(capsys, "check", str(path))
    assert code == 0, err
    assert speed_line(err) == says


def test_a_sweep_the_robots_servos_cannot_play_is_refused_naming_the_setting(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    """The paper's full sweep, 20 and 30 deg at 1 to 7 Hz: 30 deg at 5 Hz needs 600 deg/s,
    which the guard refuses on the robot's 600 deg/s servos (exit 2, before any trial)."""
    sweep = {
        "frequency_start": 1,
        "frequency_stop": 7,
        "frequency_step": 1,
        "amplitude_deg": [20, 30],
    }
    path = tmp_path / "full.yaml"
    text = shipped_yaml(
        SHIPPED["robot-free-sweep"],
        optimiser={"grid": None, "sweep": sweep},
        database=f"sqlite:///{tmp_path / 'r.db'}",
    )
    path.write_text(text, encoding="utf-8")
    code, out, err = run(capsys, "check", str(path))
    said = " ".join(err.split())
    assert code == 2, out
    assert "optimiser.sweep" in said and "(5 Hz, 30 deg)" in said, said
    assert "robot.servo_max_speed_deg_s = 600 deg/s" in said and "Traceback" not in err
    code, _out, err = run(capsys, "run", str(path))
    assert code == 2 and "(5 Hz, 30 deg)" in " ".join(err.split())
    assert not (tmp_path / "r.db").exists()
