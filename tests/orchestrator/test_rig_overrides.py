"""Per-rig overrides, the join rule, and when a worker's slot is a cross-check.

Independent truths: the campaign file's text (what each block says), a real SQLite store
for the join, and hand-made trial histories whose cross-check count is read off by eye.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import pytest

from orchestrator.campaign import cross_check
from orchestrator.campaign.setup import build_search_space
from orchestrator.campaign.worker import join_campaign, with_port
from orchestrator.campaign.worker_rig import worker_config
from orchestrator.config import parse_campaign
from orchestrator.errors import UserInputError
from orchestrator.store import Store
from orchestrator.store.records import TrialRecord
from tests.testing.campaign import campaign_yaml


def text(every: int = 2, port_b: str = "/dev/ttyACM1") -> str:
    return campaign_yaml(
        bare=True,
        name="two",
        rig={
            "port": "/dev/ttyACM0",
            "calibration": {"load": {"counts_per_newton": 40000}, "servo": {"center_counts": 2000}},
        },
        search_space={"frequency": {"min": 1.0, "max": 3.0}, "amplitude_deg": {"values": [10, 20]}},
        estimator={"checkpoint": "dragonskin-affine"},
        budget={"max_trials": 10, "max_concurrent": 2},
        rigs={
            "cross_check_every": every,
            "overrides": {
                "tank-b": {"port": port_b, "calibration": {"load": {"counts_per_newton": 21000}}},
                "tank-c": {"estimator": {"checkpoint": "other.ckpt"}},
            },
        },
    )


def config(every: int = 2, port_b: str = "/dev/ttyACM1") -> Any:
    return parse_campaign(text(every, port_b))


def test_an_override_replaces_its_blocks_whole_and_rig_still_wins() -> None:
    cfg = config()
    b = worker_config(cfg, "tank-b", None)
    assert b.rig.port == "/dev/ttyACM1"
    assert b.rig.calibration.load.counts_per_newton == 21000
    assert b.rig.calibration.servo.center_counts is None  # the block replaced whole
    assert b.estimator.checkpoint == "dragonskin-affine"  # left out: the file's
    assert worker_config(cfg, "tank-b", "/dev/ttyUSB9").rig.port == "/dev/ttyUSB9"
    c = worker_config(cfg, "tank-c", None)
    assert c.estimator.checkpoint == "other.ckpt"
    assert (c.rig.port, c.rig.calibration) == ("/dev/ttyACM0", cfg.rig.calibration)
    assert worker_config(cfg, "tank-a", None) is cfg  # no override: the file as it is
    assert b.rig.calibration.to_rig_calibration().load.counts_per_newton == 21000


def test_workers_join_with_the_same_file_only_ports_may_differ(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'r.db'}"
    with Store.open(url) as store:
        first = join_campaign(store, config(), text(), "a.yaml", "tank-a")
        # Another computer's copy: its own port (--rig, or its override's) may differ.
        again = join_campaign(
            store, with_port(config(port_b="/dev/ttyS3"), "/dev/x"), text(), "b", "tank-b"
        )
        assert again.id == first.id
        with pytest.raises(UserInputError, match=r"rigs\.overrides\.tank-b\.port"):
            join_campaign(store, config(port_b="/dev/ttyS3"), text(), "c.yaml", "tank-c")
        with pytest.raises(UserInputError, match=r"rigs\.cross_check_every"):
            join_campaign(store, config(every=3), text(), "d.yaml", "tank-b")


def _trial(index: int, worker: str | None, phase: str, status: str = "completed", **kw: Any):
    fields = {f.name: None for f in dataclasses.fields(TrialRecord)}
    fields.update(
        id=index + 1,
        campaign_id=1,
        index=index,
        attempt=1,
        status=status,
        frequency_hz=1.0 + index % 3,
        amplitude_deg=10.0,
        offset_deg=0.0,
        twi=0.1 * index,
        worker=worker,
        proposal={"phase": phase},
    )
    fields.update(kw)
    return TrialRecord(**fields)


def test_every_second_own_slot_is_due_and_a_missed_one_stays_due() -> None:
    cfg = config(every=2)
    hist = [_trial(0, "a", "initial"), _trial(1, "b", "initial")]
    assert cross_check.due(cfg, hist, "a")  # a's 2nd new slot
    assert not cross_check.due(cfg, hist[1:], "a")  # a has none yet: its 1st
    hist.append(_trial(2, "a", "model"))  # due, but nothing to check then: proposed
    assert cross_check.due(cfg, hist, "a")  # still due
    hist.append(_trial(3, "a", "cross_check"))
    assert not cross_check.due(cfg, hist, "a")
    rerun = _trial(0, "a", "initial", attempt=2)  # a re-run is not a new slot
    assert not cross_check.due(cfg, [*hist, rerun], "a")
    assert not cross_check.due(config(every=0), hist, "a")
    assert cross_check.due(config(every=1), hist, "a")


def test_the_target_is_the_best_setting_only_another_rig_has() -> None:
    cfg = config()
    space = build_search_space(cfg)
    hist = [
        _trial(0, "b", "initial", twi=0.4),  # 1 Hz
        _trial(1, "b", "initial", twi=0.9),  # 2 Hz: the best, but a has it too
        _trial(2, "b", "initial", twi=0.6),  # 3 Hz
        _trial(4, "a", "model", twi=0.1),  # 2 Hz (4 % 3 = 1)
        _trial(5, "b", "model", status="failed", twi=None, frequency_hz=2.5),
        _trial(6, None, "model", twi=0.95, frequency_hz=2.7),  # a single-rig trial: no rig
    ]
    got = cross_check.target(cfg, space, hist, "a")
    assert got is not None and got.index == 2
    assert cross_check.target(cfg, space, hist[:2], "b") is None  # only b's own


def test_rigs_that_differ_run_as_workers_and_the_single_rig_resume_refuses_them(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """With ``rigs.differ`` every trial must name its rig: ``tentacle run`` is a worker even
    without ``--worker``, and ``tentacle resume`` (the single-rig runner) says so, exit 2."""
    from orchestrator.campaign.worker import worker_mode
    from tests.testing.cli import run

    dry = (Path(__file__).resolve().parents[2] / "campaigns" / "dry-run.yaml").read_text()
    path = tmp_path / "differ.yaml"
    path.write_text(dry + "rigs: {differ: true}\n", encoding="utf-8")
    same = tmp_path / "alike.yaml"
    same.write_text(dry, encoding="utf-8")
    assert worker_mode(path, None, None) is True
    assert worker_mode(same, None, None) is False
    db = tmp_path / "shared.db"
    with Store.open(f"sqlite:///{db}") as store:  # the campaign as its first worker made it
        differ = parse_campaign(path.read_text(), str(path))
        join_campaign(store, differ, path.read_text(), str(path))
    before = db.read_bytes()
    code, _out, err = run(capsys, "resume", "dry-run", "--db", f"sqlite:///{db}")
    assert code == 2
    flat = " ".join(err.split())
    assert "rigs.differ" in flat and "--worker NAME" in flat
    assert "Traceback" not in err
    assert db.read_bytes() == before  # refused before anything was written
