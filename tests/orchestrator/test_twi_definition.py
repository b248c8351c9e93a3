"""The campaign's TWI definition: the campaign file names it, scores record it, a resume
never mixes two, and old scores (no field recorded) read as the displacement TWI."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from estimators.metrics import DEFAULT_FIELD, DEFAULT_FRAME
from orchestrator.campaign.runner import open_campaign
from orchestrator.campaign.twi_definition import recorded_twi_definition
from orchestrator.config import TwiConfig, parse_campaign
from orchestrator.errors import UserInputError
from orchestrator.store import Store
from tests.testing.campaign import campaign_yaml, line_of

CAMPAIGN = campaign_yaml(
    bare=True,
    name="unit",
    rig={"port": "sim://dragonskin?seed=1"},
    search_space={"frequency": {"min": 0.1, "max": 1.5, "unit": "ratio"}},
)


@pytest.fixture
def store(tmp_path: Path) -> Iterator[Store]:
    s = Store.open(f"sqlite:///{tmp_path / 'r.db'}")
    yield s
    s.close()


def test_the_campaign_default_is_the_project_definition() -> None:
    config = parse_campaign(CAMPAIGN, "unit.yaml")
    assert (config.twi.field, config.twi.frame) == (DEFAULT_FIELD, DEFAULT_FRAME)
    assert TwiConfig() == config.twi
    named = parse_campaign(CAMPAIGN + "twi: {field: curvature, frame: root}\n", "unit.yaml")
    assert (named.twi.field, named.twi.frame) == ("curvature", "root")


def test_a_bad_twi_key_names_the_line_and_the_choices() -> None:
    text = CAMPAIGN + "twi:\n  field: pressure\n"
    line = line_of(text, "field: pressure")
    with pytest.raises(UserInputError, match=rf"unit.yaml:{line}: twi\.field.*'angle'"):
        parse_campaign(text, "unit.yaml")


def test_old_scores_without_a_field_read_as_the_displacement_twi() -> None:
    assert recorded_twi_definition({"twi": 0.4, "frame": "lab"}) == ("displacement", "lab")
    assert recorded_twi_definition({"frame": "root", "field": "angle"}) == ("angle", "root")


def _campaign_with_one_trial(store: Store, scores: dict[str, object]) -> None:
    cid = store.create_campaign("unit", CAMPAIGN, "h", "0").id
    tid = store.begin_trial(cid, 0, 1.0, 20.0, None, None)
    store.finish_trial(tid, "completed", scores=scores, objective=0.5)


def test_a_resume_refuses_to_mix_two_twi_definitions(store: Store) -> None:
    # Trials stored under a definition the file (which does not name one) no longer means:
    # the resume is refused, with what to write to continue under the trials' own.
    other = "root" if DEFAULT_FRAME == "lab" else "lab"
    _campaign_with_one_trial(
        store, {"twi": 0.5, "tip_deflection_rad": 0.1, "frame": other, "field": "curvature"}
    )
    config = parse_campaign(CAMPAIGN, "unit.yaml")
    with pytest.raises(UserInputError, match=r"(?s)twi\.field.*field: curvature, frame: " + other):
        open_campaign(store, config, CAMPAIGN, resume=True, extend=False, where="f.yaml")
    named = CAMPAIGN + f"twi: {{field: curvature, frame: {other}}}\n"
    ok = open_campaign(
        store, parse_campaign(named, "f.yaml"), named, resume=True, extend=True, where="f"
    )
    assert ok.name == "unit"


def test_a_resume_under_the_same_definition_is_unchanged(store: Store) -> None:
    _campaign_with_one_trial(store, {"twi": 0.5, "frame": DEFAULT_FRAME, "field": DEFAULT_FIELD})
    config = parse_campaign(CAMPAIGN, "unit.yaml")
    assert open_campaign(store, config, CAMPAIGN, resume=True, extend=False, where="f").name == (
        "unit"
    )


@pytest.mark.slow
def test_rescore_recomputes_the_stored_recordings_under_a_named_definition(
    store: Store,
) -> None:
    import json
    import math

    from drivers.sim.twin import Twin
    from drivers.waveform import Waveform
    from estimators.estimator import FrozenEstimator
    from estimators.metrics import score_trial
    from orchestrator.api import rescore_campaign

    twin = Twin.from_preset("dragonskin", seed=1)
    wave = Waveform(1.3, math.radians(20), warmup_cycles=1, measured_cycles=3)
    rec = twin.recording_of(twin.run_waveform(wave, 1000.0, trial_index=0))
    named = CAMPAIGN + "twi: {field: curvature, frame: lab}\n"
    cid = store.create_campaign("unit", named, "h", "0").id
    tid = store.begin_trial(cid, 0, 1.3, 20.0, None, None)
    old = {"twi": 0.5, "tip_deflection_rad": 0.1, "thrust_mean_n": 0.0, "frame": "lab"}
    store.finish_trial(tid, "completed", recording=rec, scores=old, objective=0.5)
    record = store.get_campaign("unit")
    shape = FrozenEstimator.load("dragonskin-affine").estimate(rec)
    for options, field, frame in (
        ({}, "curvature", "lab"),  # the campaign file's own definition, its own estimator
        ({"twi_field": "angle", "twi_frame": "root"}, "angle", "root"),
    ):
        doc = rescore_campaign(store, record, None, **options)
        assert (doc["twi_field"], doc["twi_frame"]) == (field, frame)
        (rescore,) = store.rescores(cid)
        stored = json.loads(json.dumps(rescore.scores))
        assert (stored["field"], stored["frame"]) == (field, frame)
        w = rec.waveform
        expected = score_trial(
            shape, rec.t_s, rec.thrust_n, w.frequency_hz, w.warmup_cycles, w.measured_cycles,
            frame=frame, field=field,
        )  # fmt: skip
        assert rescore.twi == pytest.approx(expected.twi, rel=1e-12)
    (trial,) = store.trials(cid)
    assert trial.scores == old  # the original stays, and stays readable
    with pytest.raises(UserInputError, match="--twi-field"):
        rescore_campaign(store, record, None, twi_field="pressure")
