"""Every command of docs/quickstart-real-rig.md, as written, against the compiled firmware
under simavr (issue 29): a changed doc that breaks a command breaks this test.

The doc is taken apart by tests/testing/quickstart.py: each YAML block is written to the file
its first line names (``# session-plan.yaml``), the python block (the drift check) is run,
and every line of the shell blocks is run in the doc's order in one working folder,
``tentacle`` lines through the CLI launcher. The board is the one the doc's "Rehearse on the
twin's firmware" serves (its ``tentacle sim serve`` line, started in the background): the
compiled firmware on libsimavr on the twin, in real time, on a pty linked at ``./ttyACM0``
and seen as ``usb:A10K7QX2`` through a by-id folder.

What the test changes, and only this:

- the device path ``/dev/ttyACM0``, which a test cannot create, becomes the served link
  ``./ttyACM0`` (as the rehearsal tells a reader to), in commands, the campaign file and the
  drift check; nothing else in them changes;
- TENTACLE_SERIAL_BY_ID names the served by-id folder (the doc's ``export``), and
  XDG_CONFIG_HOME a temp folder (where ``service install`` writes its unit);
- what the doc calls the reader's choice is made small: the plan's ``random.count`` (4
  waves), the campaign's ``budget.max_trials`` (2) and protocol (1 warm-up and 4 measured
  cycles, 0.5 s settle and rest), the drift check's ``SECONDS`` (20);
- ``mkdir -p`` is done here; ``systemctl``, ``loginctl`` and ``journalctl`` are not run (no
  systemd user session: the unit ``service install`` wrote is checked instead); a ``tmux``
  or ``nohup`` line must wrap a ``tentacle`` command this test ran.

What a lab brings, the test makes from the twin's truth: ``take.mp4`` is rendered
(tests/testing/session_video.py, not the labeller) from the shape the co-simulation really
played (the served board's ``--truth-dir``), ``camera.yaml`` beside it; the held-back
``labels-2/`` is a second session (another seed) recorded and labelled the same way;
``rig calibrate``'s questions are answered on stdin (200 g, hung on the served board when
the command asks).

Each command must exit 0, and its effect is checked against an independent truth: the
session's waves against the plan; each label's clock offset against the camera start the
video was rendered with (a third of a frame) and its shape against the twin's truth; the
trained estimator's error on the held-back session (NRMSE and relative tip error); the
calibration against the twin's own counts per newton, potentiometer wiring and first mode in
water (tests/testing/rig_truth.py's tolerances); the campaign's database holding its budget
of completed trials, resume adding none; the plots, ports and unit files on disk.
"""

from __future__ import annotations

import glob
import json
import math
import os
import re
import shlex
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from drivers.sim.protocol_simavr import parse_simavr_options, truth_from_blob, wave_of_blob
from drivers.sim.twin import Twin
from estimators.dataset import load_dataset
from orchestrator.trial_state import TrialStatus
from tests.testing.campaign import rows
from tests.testing.cli import env, run_tentacle
from tests.testing.cosim import require_simavr
from tests.testing.quickstart import DOC, Asking, Block, ServedBoard, blocks, tentacle_lines
from tests.testing.rig_truth import F0_RATIO, first_mode_in_water_hz, plant_pot_counts
from tests.testing.session_video import FilmedWave, film, flashes

pytestmark = pytest.mark.slow
DEVICE = "/dev/ttyACM0"
CHOICES: dict[str, dict[str, Any]] = {  # the reader's choices, made small
    "session-plan.yaml": {"random": {"count": 4}},
    "my-campaign.yaml": {
        "budget": {"max_trials": 2},
        "protocol": {"settle_s": 0.5, "warmup_cycles": 1, "measured_cycles": 4, "rest_s": 0.5},
    },
}
DRIFT_SECONDS = 20
NOT_RUN = ("systemctl", "loginctl", "journalctl")
WRAPPERS = ("tmux", "nohup")
CAMERA: dict[str, Any] = {
    "root_px": [160, 30],
    "mm_per_px": 2.0,
    "fps": 30.0,
    "sync_led_px": [40.0, 40.0],
}
MASS_G = 200.0
HELD_BACK_SEED = 5  # 4.1 Hz at 25 deg: inside the range the 4 training waves span


class Lab:
    """The working folder, the served board and what has been run, in the doc's order."""

    def __init__(self, work: Path) -> None:
        self.work = work
        self.board: ServedBoard | None = None
        self.twin: Twin | None = None
        self.ran: list[list[str]] = []  # the doc's tentacle lines, as written
        self.truths: dict[str, list[bytes]] = {}  # session folder -> its waves' truths
        self.measured: dict[str, Any] = {}
        self.seconds: list[tuple[str, float]] = []  # each command's wall time, for the log

    @property
    def link(self) -> str:
        return str(self.work / "ttyACM0")

    def tentacle(self, words: list[str], **kw: Any) -> subprocess.CompletedProcess[str]:
        t0 = time.monotonic()
        done = run_tentacle(*words, cwd=self.work, **kw)
        self.seconds.append((shlex.join(words)[:60], round(time.monotonic() - t0, 1)))
        assert done.returncode == 0, f"tentacle {shlex.join(words)}:\n{done.stderr[-3000:]}"
        return done

    def new_truths(self, before: set[str]) -> list[bytes]:
        names = sorted(set(os.listdir(self.work / "truth")) - before)
        return [(self.work / "truth" / n).read_bytes() for n in names if n.endswith(".npz")]


def _write_yaml(lab: Lab, block: Block) -> None:
    first = block.body.splitlines()[0]
    match = re.fullmatch(r"# (\S+\.yaml)", first.strip())
    assert match, f"{DOC.name}:{block.line}: a YAML block names its file on its first line"
    name = match.group(1)
    data = yaml.safe_load(block.body.replace(DEVICE, lab.link))
    for key, values in CHOICES.get(name, {}).items():
        assert key in data, f"{name}: no {key!r} to choose"
        data[key] = {**data[key], **values}
    (lab.work / name).write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")


def _run_python(lab: Lab, block: Block) -> None:
    """The drift check: the device path and its ``SECONDS`` replaced, nothing else."""
    code, n = re.subn(r"^SECONDS = \d+", f"SECONDS = {DRIFT_SECONDS}", block.body, flags=re.M)
    assert n == 1, f"{DOC.name}:{block.line}: the drift check's SECONDS = N line"
    assert DEVICE in code
    code = code.replace(DEVICE, lab.link)
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=lab.work, env=env(), text=True,
        capture_output=True, timeout=DRIFT_SECONDS + 120,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    match = re.search(r"drift steps over 5 s \(kPa\): \[([^\]]*)\]", done.stdout)
    assert match, done.stdout
    steps = [float(v) for v in match.group(1).split()]
    # The twin's thermal drift is ~0.01 kPa per 5 s (the doc); the 10-bit ADC's step is
    # 0.1 kPa, dithered by the sensor noise: a mean of 5000 samples is good to ~0.005.
    assert len(steps) == 3 and all(0.0 < s < 0.05 for s in steps), steps
    lab.measured["drift_steps_kpa"] = steps


def _run_shell(lab: Lab, block: Block) -> None:
    for line, words in block.lines():
        where = f"{DOC.name}:{line}"
        if words[0] == "tentacle":
            _tentacle(lab, words[1:])
            lab.ran.append(words[1:])
        elif words[:2] == ["mkdir", "-p"]:
            for folder in words[2:]:
                (lab.work / folder).mkdir(parents=True, exist_ok=True)
        elif words[0] in NOT_RUN:
            continue
        elif words[0] in WRAPPERS:
            inner = next(shlex.split(w) for w in words if w.startswith("tentacle"))
            if words[0] == "nohup":
                inner = words[1 : words.index(">")]
            assert inner[1:] in lab.ran, f"{where}: {inner} is not a command this test ran"
        else:
            pytest.fail(f"{where}: {words[0]!r}: this test does not know how to run it")


def _tentacle(lab: Lab, words: list[str]) -> None:
    """One ``tentacle`` line: the device path mapped, globs expanded as a shell does."""
    args: list[str] = []
    for word in words:
        word = word.replace(DEVICE, lab.link)
        matched = sorted(glob.glob(word, root_dir=lab.work)) if "*" in word else []
        args += matched or [word]
    head = tuple(words[:2])
    if head == ("sim", "serve"):
        _serve(lab, args)
        return
    if words[0] == "label":
        _film_session(lab, Path(args[args.index("--recording") + 1]), lab.work / args[1])
    if head == ("estimator", "evaluate"):
        _held_back_session(lab, Path(args[-1]).parent)
    if head == ("rig", "calibrate"):
        _calibrate(lab, args)
        return
    before = set(os.listdir(lab.work / "truth"))
    done = lab.tentacle(args)
    CHECKS.get(head, CHECKS.get(head[:1], _nothing))(lab, args, done, before)


def _nothing(*_: Any) -> None:
    """A command with no effect to check beyond its exit status."""


def _serve(lab: Lab, args: list[str]) -> None:
    lab.board = ServedBoard(args, lab.work)
    for link in lab.board.links:
        assert os.readlink(link) == lab.board.served["pty"]
    assert Path(lab.link) in lab.board.links
    preset, seed, *_ = parse_simavr_options(args[2])
    lab.twin = Twin.from_preset(preset, seed=seed)


def _after_record(lab: Lab, args: list[str], done: Any, before: set[str]) -> None:
    session = Path(lab.work, args[args.index("--out") + 1])
    plan = yaml.safe_load((lab.work / args[2]).read_text(encoding="utf-8"))
    waves = json.loads((session / "session.json").read_text())["waves"]
    assert len(waves) == plan["random"]["count"] and all(w["valid"] for w in waves)
    truths = lab.new_truths(before)
    picked = []
    for w in waves:  # the truth of each wave the session played, in its order
        blob = next(
            b for b in truths
            if math.isclose(wave_of_blob(b).frequency_hz, w["frequency_hz"], rel_tol=1e-4)
            and math.isclose(
                wave_of_blob(b).amplitude_rad, math.radians(w["amplitude_deg"]), rel_tol=1e-4
            )
        )  # fmt: skip
        picked.append(blob)
    lab.truths[session.name] = picked


def _film_session(lab: Lab, session: Path, video: Path) -> None:
    """``take.mp4`` and ``camera.yaml``, as the lab's camera would have them."""
    assert lab.twin is not None
    waves = json.loads((lab.work / session / "session.json").read_text())["waves"]
    filmed = []
    for entry, blob in zip(waves, lab.truths[session.name], strict=True):
        truth = truth_from_blob(lab.twin, blob)
        assert truth is not None
        rate = 1000.0  # the plan's sample_rate_hz
        lit = flashes(entry["samples"], entry["sync_every"], rate)
        assert len(lit) == entry["sync_flashes"]
        duration = entry["samples"] / rate
        filmed.append(
            FilmedWave(truth.t_s, truth.q, truth.t_s, truth.base_angle_rad, lit, duration)
        )
    gaps = [0.4 + 0.13 * (k % 3) for k in range(len(filmed))]  # rests the labeller is not told
    t0 = time.monotonic()
    starts = film(filmed, gaps, CAMERA, video, 1000.0, size=(320, 180))
    lab.seconds.append((f"film {video.name}", round(time.monotonic() - t0, 1)))
    lab.measured.setdefault("starts", {})[session.name] = starts
    (lab.work / "camera.yaml").write_text(yaml.safe_dump(CAMERA), encoding="utf-8")


def _after_label(lab: Lab, args: list[str], done: Any, before: set[str]) -> None:
    session = Path(args[args.index("--recording") + 1]).name
    out = lab.work / args[args.index("--out") + 1]
    files = sorted(out.glob("wave-*.npz"))
    starts = lab.measured["starts"][session]
    assert len(files) == len(starts)
    assert lab.twin is not None
    errors = []
    for file, start, blob in zip(files, starts, lab.truths[session], strict=True):
        data = load_dataset(file)
        # Found on the camera's timeline by the flashes alone: within a third of a frame.
        assert abs(data.provenance["sync"]["offset_s"] + start) < (1 / 3) / CAMERA["fps"]
        truth = truth_from_blob(lab.twin, blob)
        assert truth is not None
        ok = data.label_valid
        true_q = np.column_stack(
            [np.interp(data.label_t_s[ok], truth.t_s, truth.q[:, j]) for j in (0, 1)]
        )
        span = np.ptp(true_q, axis=0)
        errors.append(np.sqrt(np.mean((data.label_q[ok] - true_q) ** 2, axis=0)) / span)
    worst = float(np.max(errors))
    lab.measured.setdefault("label_nrmse", {})[session] = round(worst, 4)
    assert worst < 0.12, errors  # each label's q against the twin's own, per wave


def _held_back_session(lab: Lab, labels: Path) -> None:
    """``labels-2/``: a second session (another seed), recorded and labelled as the first."""
    if (lab.work / labels).exists():
        return
    plan = yaml.safe_load((lab.work / "session-plan.yaml").read_text(encoding="utf-8"))
    plan["name"] += "-held-back"
    plan["random"] = {**plan["random"], "count": 1, "seed": HELD_BACK_SEED}
    (lab.work / "held-back-plan.yaml").write_text(yaml.safe_dump(plan), encoding="utf-8")
    port = "usb:A10K7QX2"
    before = set(os.listdir(lab.work / "truth"))
    record = ["rig", "record", "held-back-plan.yaml", "--port", port, "--out", "session-2/"]
    _after_record(lab, record, lab.tentacle(record), before)
    _film_session(lab, Path("session-2"), lab.work / "take-2.mp4")
    label = ["label", "take-2.mp4", "--calibration", "camera.yaml", "--recording"]
    label += ["session-2/", "--out", str(labels) + "/"]
    _after_label(lab, label, lab.tentacle(label), set())


def _after_evaluate(lab: Lab, args: list[str], done: Any, before: set[str]) -> None:
    """Table I as the command printed it: the estimator's error on the held-back session."""
    shown = {}
    for row in ("NRMSE seg. 1", "NRMSE seg. 2", "Rel. tip err.", "Abs. tip err. [mm]"):
        line = next(ln for ln in done.stdout.splitlines() if row in ln)
        shown[row] = float(re.findall(r"(\d+(?:\.\d+)?)", line.split(row, 1)[1])[0])
    lab.measured["evaluate"] = shown
    # A session of 4 waves trains a rougher estimator than the shipped ones (40 waves).
    assert shown["NRMSE seg. 1"] < 20 and shown["Rel. tip err."] < 15, shown


def _calibrate(lab: Lab, args: list[str]) -> None:
    asking = Asking(args, lab.work)
    asking.answer("known mass to hang on the load cell (g)", f"{MASS_G:g}")
    for step in ("pressure", "servo", "f0", "load"):
        asking.answer(f"calibrate {step} now?", "y")
    assert lab.board is not None and lab.twin is not None
    asking.out.wait_for("hang the mass", asking.proc, 300)
    assert lab.board.request(f"hang {MASS_G:g}").startswith("HUNG ")
    asking.answer("hang the mass", "")
    code, _, err = asking.finish()
    assert lab.board.request("hang 0") == "HUNG 0"
    assert code == 0, err[-3000:]
    file = lab.work / args[args.index("--file") + 1]
    (entry,) = yaml.safe_load(file.read_text(encoding="utf-8"))["rigs"].values()
    steps = entry["steps"]
    cpn = lab.twin.calibration.load.counts_per_newton
    assert steps["load"]["route"] == "known mass"
    assert steps["load"]["counts_per_newton"] == pytest.approx(cpn, rel=0.025)
    assert steps["servo"]["gain"] == pytest.approx(1.0, abs=0.01)
    assert abs(steps["servo"]["offset_deg"]) < 0.2
    low, high = plant_pot_counts()
    suggested = steps["servo"]["pot_counts_suggested"]
    assert abs(suggested[0] - low) <= 2 and abs(suggested[1] - high) <= 2
    ratio = steps["f0"]["f0_hz"] / first_mode_in_water_hz(lab.twin)
    assert F0_RATIO[0] <= ratio <= F0_RATIO[1], ratio
    lab.measured["calibration"] = {
        "counts_per_newton": [steps["load"]["counts_per_newton"], cpn],
        "servo_gain": steps["servo"]["gain"],
        "servo_offset_deg": steps["servo"]["offset_deg"],
        "pot_counts_suggested": [suggested, [round(low, 1), round(high, 1)]],
        "f0_ratio": round(ratio, 4),
    }


def _campaign_trials(lab: Lab) -> list[dict[str, object]]:
    return rows(lab.work / "tank.db")


def _after_run(lab: Lab, args: list[str], done: Any, before: set[str]) -> None:
    trials = _campaign_trials(lab)
    budget = CHOICES["my-campaign.yaml"]["budget"]["max_trials"]
    assert sum(t["status"] == TrialStatus.COMPLETED for t in trials) == budget, trials
    lab.measured["trials"] = [(t["status"], t["objective"]) for t in trials]


def _after_resume(lab: Lab, args: list[str], done: Any, before: set[str]) -> None:
    assert [(t["status"], t["objective"]) for t in _campaign_trials(lab)] == lab.measured["trials"]


def _after_ports(lab: Lab, args: list[str], done: Any, before: set[str]) -> None:
    assert "usb:A10K7QX2" in done.stdout


def _after_service(lab: Lab, args: list[str], done: Any, before: set[str]) -> None:
    unit = Path(os.environ["XDG_CONFIG_HOME"], "systemd/user/tentacle-ds-tank-2026-12-12.service")
    assert "--resume-if-started" in unit.read_text(encoding="utf-8")


def _after_plot(lab: Lab, args: list[str], done: Any, before: set[str]) -> None:
    assert any((lab.work / args[args.index("--out") + 1]).iterdir())


CHECKS = {
    ("rig", "record"): _after_record,
    ("label",): _after_label,
    ("estimator", "evaluate"): _after_evaluate,
    ("run",): _after_run,
    ("resume",): _after_resume,
    ("rig", "ports"): _after_ports,
    ("service", "install"): _after_service,
    ("results", "plot"): _after_plot,
}


def test_the_doc_holds_only_what_this_test_runs() -> None:
    """Every block is of a kind this test runs, every YAML names its file, every shell line
    is one it knows: a new kind of step in the doc fails here, in seconds."""
    for block in blocks():
        where = f"{DOC.name}:{block.line}"
        if block.kind in ("yaml", "yml"):
            assert re.fullmatch(r"# \S+\.yaml", block.body.splitlines()[0]), where
        elif block.shell:
            for line, words in block.lines():
                known = ("tentacle", "mkdir", *NOT_RUN, *WRAPPERS)
                assert words[0] in known, f"{DOC.name}:{line}: {words[0]!r}"
        else:
            assert block.kind == "python", where
    assert len(tentacle_lines()) >= 10


@pytest.mark.timeout(900)  # the board is real time (or slower, if starved)
def test_every_command_of_the_quickstart_runs_on_the_compiled_firmware(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    require_simavr()
    work = tmp_path / "lab"
    work.mkdir()
    monkeypatch.setenv("TENTACLE_SERIAL_BY_ID", str(work / "by-id"))
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "config"))
    lab = Lab(work)
    try:
        for block in blocks():
            if block.kind in ("yaml", "yml"):
                _write_yaml(lab, block)
            elif block.kind == "python":
                _run_python(lab, block)
            else:
                _run_shell(lab, block)
    finally:
        if lab.board is not None:
            code, seconds = lab.board.stop()
            print("measured:", json.dumps(lab.measured))
            print("seconds:", json.dumps(lab.seconds))
            assert code == 0 and seconds < 10, (code, seconds)
            assert not any(link.is_symlink() for link in lab.board.links)
    # Complete: every tentacle line of the doc ran, in its order, as written.
    assert lab.ran == [words for _, words in tentacle_lines()]
