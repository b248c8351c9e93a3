"""How an attempt ends: the exception -> status table, the one settle(), the final states,
and the store's named errors.

Independent truths: scripted exceptions of the drivers' own types (what each must become
is the documented rule in docs/campaigns.md, written out here literally), a recording whose
quality says the port came back, and a real SQLite database refusing a second campaign of
the same name and a second close of the same trial.
"""

from __future__ import annotations

import sqlite3
from pathlib import Path

import numpy as np
import pytest

from drivers.errors import PortLostError, ProtocolError, RigError, SafetyLimitError, StallError
from drivers.recording import Recording, RecordingQuality
from drivers.waveform import Waveform
from orchestrator.campaign.trial_measure import TrialRefused, Verdict, classify, settle
from orchestrator.trial_state import TrialStatus


@pytest.mark.parametrize(
    ("exc", "status", "rig_lost", "reason"),
    [
        (
            SafetyLimitError("speed", 20.0, 10.0, "rad/s"),
            "abandoned",
            False,
            "refused by the rig's safety limits: waveform refused by safety limit speed",
        ),
        (PortLostError("port gone"), "interrupted", True, "rig lost: PortLostError: port gone"),
        (StallError("STATUS unanswered"), "interrupted", True, "rig lost: StallError: STATUS"),
        (
            StallError("no frame for 2 s", samples_received=120),
            "failed",
            False,
            "rig: StallError: no frame for 2 s",
        ),
        (ProtocolError("bad frame"), "failed", False, "rig: ProtocolError: bad frame"),
        (TrialRefused("metrics: no whole cycle"), "failed", False, "refused: metrics: no whole"),
    ],
)
def test_each_exception_ends_a_trial_as_the_table_says(
    exc: Exception, status: str, rig_lost: bool, reason: str
) -> None:
    verdict = classify(exc)
    assert verdict.status == status  # the stored string, unchanged
    assert verdict.rig_lost is rig_lost
    assert verdict.reason is not None and verdict.reason.startswith(reason)


def test_a_safety_refusal_is_abandoned_although_it_is_a_rig_error() -> None:
    # SafetyLimitError is a RigError too: the table is read top to bottom.
    exc = SafetyLimitError("amplitude", 1.0, 0.5, "rad")
    assert isinstance(exc, RigError)
    assert classify(exc).status is TrialStatus.ABANDONED


@pytest.mark.parametrize("exc", [ValueError("bug"), KeyError("x"), RuntimeError("boom")])
def test_an_exception_the_table_does_not_name_is_raised(exc: Exception) -> None:
    with pytest.raises(type(exc)):
        classify(exc)


def _recording(reconnects: int) -> Recording:
    n = 10
    t = np.arange(n) / 100.0
    return Recording(
        t_s=t,
        commanded_angle_rad=np.zeros(n),
        measured_angle_rad=np.zeros(n),
        pressure_kpa=np.full((n, 3), 101.3),
        thrust_n=np.zeros(n),
        pressure_counts=np.zeros((n, 3), dtype=np.int32),
        load_counts=np.zeros(n, dtype=np.int32),
        sample_rate_hz=100.0,
        waveform=Waveform(1.0, 0.1, warmup_cycles=1, measured_cycles=1),
        quality=RecordingQuality(reconnects=reconnects, valid=False, reasons=("gap of 0.5 s",)),
    )


def test_a_failed_recording_that_lost_the_port_is_interrupted_not_failed() -> None:
    failed = Verdict(TrialStatus.FAILED, "invalid recording: gap of 0.5 s")
    settled = settle(failed, _recording(reconnects=1))
    assert settled.status == "interrupted"
    assert settled.rig_lost and settled.came_back
    assert settled.reason == "rig lost: gap of 0.5 s"
    # Without a reconnect the same failure is the setting's.
    assert settle(failed, _recording(reconnects=0)) == failed
    assert settle(failed, None) == failed
    completed = Verdict(TrialStatus.COMPLETED, None)
    assert settle(completed, _recording(reconnects=1)) == completed


def test_which_states_are_final() -> None:
    final = {s.value for s in TrialStatus if s.is_final()}
    assert final == {"completed", "failed", "abandoned", "interrupted"}
    assert not TrialStatus.RUNNING.is_final() and not TrialStatus.PROPOSED.is_final()


def test_the_store_names_its_errors(tmp_path: Path) -> None:
    from orchestrator.store.store import (
        BadStatus,
        CampaignExists,
        DuplicateCampaign,
        NotFound,
        Store,
        TrialClosed,
    )

    db = tmp_path / "r.db"
    with Store.open(f"sqlite:///{db}") as store:
        c = store.create_campaign("c", "name: c\n", "h" * 64, "0")
        with pytest.raises(DuplicateCampaign, match="already exists"):
            store.create_campaign("c", "name: c\n", "h" * 64, "0")
        assert CampaignExists is DuplicateCampaign
        tid = store.begin_trial(c.id, 0, 1.0, 10.0, None)
        store.finish_trial(tid, TrialStatus.FAILED, reason="scripted")
        with pytest.raises(TrialClosed, match="already closed"):
            store.finish_trial(tid, "completed")
        with pytest.raises(BadStatus, match="status"):
            store.finish_trial(tid, "running")
        with pytest.raises(BadStatus, match="status"):
            store.mark_trial(tid, "rig-lost", "not a status")
        with pytest.raises(NotFound, match="no trial with id 999"):
            store.mark_trial(999, "interrupted", "x")
        for error in (DuplicateCampaign, TrialClosed, BadStatus, NotFound):
            assert issubclass(error, ValueError)  # callers catching ValueError still do
    # The stored status is the plain string, as before the enum.
    with sqlite3.connect(db) as con:
        assert con.execute("SELECT status, reason FROM trials").fetchall() == [
            ("failed", "scripted")
        ]


def test_fault_fields_are_the_integer_counters_of_a_recording() -> None:
    from orchestrator.faults import FAULT_FIELDS, LINK_FAULTS
    from orchestrator.store.models import Trial

    assert FAULT_FIELDS == (
        "frames_expected",
        "frames_received",
        "frames_dropped",
        "crc_errors",
        "resyncs",
        "stalls",
        "reconnects",
    )
    assert LINK_FAULTS == ("frames_dropped", "crc_errors", "resyncs", "stalls", "reconnects")
    for name in FAULT_FIELDS:  # each one a column of the trials table
        assert name in Trial.__table__.columns


def test_the_real_parts_satisfy_the_loops_protocols() -> None:
    """The seams in protocols.py describe the real rig, estimator and optimiser."""
    from orchestrator import protocols
    from orchestrator.campaign.setup import build_proposer, load_estimator, open_rig
    from orchestrator.config import load_campaign

    config = load_campaign(Path(__file__).parents[2] / "campaigns" / "dry-run.yaml")
    assert isinstance(load_estimator(config), protocols.Estimator)
    assert isinstance(build_proposer(config), protocols.Proposer)
    rig = open_rig(config)  # the simulated rig of the dry run (sim://)
    try:
        assert isinstance(rig, protocols.Rig)
    finally:
        rig.close()
    assert not isinstance(object(), protocols.Rig)
