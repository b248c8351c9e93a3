"""``objectives:`` and ``constraints:`` in the campaign file: refused where wrong, with the
file, line and key; absent, the campaign means exactly what it meant (its canonical dump,
so its hash, has the keys it had before they existed)."""

from __future__ import annotations

import json
from pathlib import Path

from orchestrator.config import canonical_json, load_campaign
from tests.testing.campaign import CONSTRAINED, TWO_OBJECTIVES, campaign_yaml, line_of
from tests.testing.refusals import refused

# The top-level keys of the canonical dump before issue 27 (main at e23d25f).
KEYS_BEFORE = {
    "name", "tentacle", "rig", "search_space", "objective", "twi", "optimiser", "protocol",
    "estimator", "budget", "failure_budget", "rigs", "database",
}  # fmt: skip


def test_objective_and_objectives_together_is_refused_naming_the_key_and_line(
    tmp_path: Path,
) -> None:
    sections = {**TWO_OBJECTIVES, "objective": {"metric": "twi"}}
    text = campaign_yaml(**sections)
    (tmp_path / "c.yaml").write_text(text)
    line = line_of(text, "objectives:")
    refused(
        ["check", "c.yaml"],
        tmp_path,
        f"c.yaml:{line}: objectives: objective: and objectives: together",
    )


def test_an_angle_bound_without_its_unit_is_refused_at_its_line(tmp_path: Path) -> None:
    text = campaign_yaml(
        **{**CONSTRAINED, "constraints": [{"metric": "tip_deflection", "max": 30}]}
    )
    (tmp_path / "c.yaml").write_text(text)
    line = line_of(text, "tip_deflection, max: 30")
    refused(
        ["check", "c.yaml"],
        tmp_path,
        f"c.yaml:{line}: constraints[0].max: tip_deflection is an angle: write max_deg (degrees)",
    )


def test_a_one_objective_acquisition_beside_several_objectives_is_refused(tmp_path: Path) -> None:
    sections = {
        **TWO_OBJECTIVES,
        "optimiser": {**TWO_OBJECTIVES["optimiser"], "acquisition": "ucb"},
    }
    text = campaign_yaml(**sections)
    (tmp_path / "c.yaml").write_text(text)
    refused(["check", "c.yaml"], tmp_path, "optimiser.acquisition: ucb models one objective alone")


def test_a_file_without_them_dumps_the_keys_it_dumped_before(tmp_path: Path) -> None:
    path = tmp_path / "c.yaml"
    path.write_text(campaign_yaml())
    config = load_campaign(path, check_files=False)
    assert set(json.loads(canonical_json(config))) == KEYS_BEFORE
    assert config.objectives is None and config.constraints is None


def test_the_first_of_several_objectives_is_the_campaigns_objective(tmp_path: Path) -> None:
    path = tmp_path / "c.yaml"
    path.write_text(campaign_yaml(**TWO_OBJECTIVES))
    config = load_campaign(path, check_files=False)
    assert (config.objective.metric, config.objective.direction) == ("twi", "maximize")
    assert [o.metric for o in config.objectives or []] == ["twi", "thrust"]
