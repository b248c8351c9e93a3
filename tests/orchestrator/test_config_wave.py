"""The search over the wave in the campaign file (``search_space.offset_deg``, ``shape``,
``rise_fraction``, ``linear_constraints``): refused where wrong, exit 2 with the file, line
and field and nothing written; absent, the file's search space dumps exactly the keys it
dumped before them (so its hash, and what it means, are unchanged).

Truth: the field and line of each mistake, read off the YAML text the test wrote; the
search space's keys on main before issue 27's wave fields.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from orchestrator.config import canonical_json, load_campaign
from tests.testing.campaign import WAVE_SHAPES, campaign_yaml, line_of
from tests.testing.refusals import refused

# search_space's keys in the canonical dump before the wave's fields (main at 05a5a3a).
SPACE_KEYS_BEFORE = {"frequency", "amplitude_deg", "abandoned"}


def _wave(**space: Any) -> dict[str, Any]:
    return {**WAVE_SHAPES, "search_space": {**WAVE_SHAPES["search_space"], **space}}


def test_a_file_without_them_dumps_the_search_space_it_dumped_before(tmp_path: Path) -> None:
    path = tmp_path / "c.yaml"
    path.write_text(campaign_yaml())
    config = load_campaign(path, check_files=False)
    assert set(json.loads(canonical_json(config))["search_space"]) == SPACE_KEYS_BEFORE
    assert not config.search_space.searches_wave


@pytest.mark.parametrize(
    ("space", "words", "message"),
    [
        (
            {"rise_fraction": [0.3, 0.6]},
            "rise_fraction:",
            "search_space.rise_fraction: the rise fraction is the asymmetric wave's",
        ),
        (
            {"linear_constraints": ["amplitude_deg + 2*offset <= 40"]},
            "amplitude_deg + 2*offset <= 40",
            "search_space.linear_constraints[0]: unknown parameter 'offset' (the space has "
            "frequency_hz, amplitude_deg, offset_deg, rise_fraction) at column 19",
        ),
        (
            {"offset_deg": [-60, 5]},
            "offset_deg:",
            "search_space.offset_deg: [-60, 5] deg reaches outside rig.limits offset range",
        ),
        (
            {"shape": ["triangle", "square"]},
            "shape:",
            "search_space.shape",
        ),
        (
            {"linear_constraints": ["frequency_hz >= 10"]},
            "linear_constraints:",
            "search_space.linear_constraints: no wave of the space meets the speed limit",
        ),
    ],
)
def test_a_bad_wave_field_is_refused_naming_it_and_its_line(
    tmp_path: Path, space: dict[str, Any], words: str, message: str
) -> None:
    text = campaign_yaml(**_wave(**space))
    (tmp_path / "c.yaml").write_text(text)
    line = line_of(text, words)
    refused(["check", "c.yaml"], tmp_path, f"c.yaml:{line}: ", message)


def test_the_wave_beside_several_objectives_is_refused(tmp_path: Path) -> None:
    sections = {
        **_wave(),
        "objective": None,
        "objectives": [{"metric": "twi"}, {"metric": "thrust"}],
    }
    text = campaign_yaml(**sections)
    (tmp_path / "c.yaml").write_text(text)
    refused(
        ["check", "c.yaml"],
        tmp_path,
        f"c.yaml:{line_of(text, 'objectives:')}: objectives: the search over the wave",
        "takes one objective and no outcome constraints",
    )
