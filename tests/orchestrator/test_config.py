"""Campaign files: validation messages (file:line: field path: what), hashing, resume diffs.

Line numbers are checked against where the text under test actually sits in the file we
wrote (found by searching the text), not against anything the loader computes.
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import pytest

from orchestrator.config import (
    DEFAULT_F0_HZ,
    FROZEN_DIR,
    CampaignConfig,
    compare_configs,
    config_hash,
    load_campaign,
    parse_campaign,
)
from orchestrator.errors import UserInputError
from tests.testing.config_files import error_at, good_text, line_of, load_error, write


def test_good_file_loads_with_defaults_and_si_views(tmp_path: Path) -> None:
    path = write(tmp_path, good_text(tmp_path))
    cfg = load_campaign(path, check_files=False)
    assert cfg.name == "t1"
    assert cfg.optimiser.acquisition == "ei_plus"
    assert cfg.optimiser.exploration_ratio == 0.8
    assert cfg.optimiser.initial_design == 4
    assert cfg.tentacle.length_mm == 220.0
    assert cfg.length_m == pytest.approx(0.22)
    assert cfg.f0_hz == 3.2  # the paper's Dragon Skin value
    assert cfg.frequency_bounds_hz == (0.5, 6.0)
    assert cfg.amplitude_bounds_deg == (10, 30)
    assert cfg.rig.simulated
    assert cfg.source == path


def test_bad_number_names_file_line_path_and_expectation(tmp_path: Path) -> None:
    path = write(
        tmp_path, good_text(tmp_path).replace("exploration_ratio: 0.8", "exploration_ratio: high")
    )
    msg = load_error(path)
    line = line_of(path, "exploration_ratio")
    assert msg.startswith(
        f"{path}:{line}: optimiser.exploration_ratio: expected a number between 0 and"
    )
    assert msg.endswith("got 'high'")
    assert "Traceback" not in msg


@pytest.mark.parametrize(
    ("wrong", "right", "needle"),
    [
        ("optimiser:", "optimizer:", "optimizer:"),
        ("measured_cycles:", "measured_cycle:", "measured_cycle:"),
        ("max_trials:", "max_trails:", "max_trails:"),
    ],
)
def test_unknown_key_suggests_the_nearest_known_one(
    tmp_path: Path, wrong: str, right: str, needle: str
) -> None:
    path = write(tmp_path, good_text(tmp_path).replace(wrong, right))
    msg = load_error(path)
    line = line_of(path, needle)
    assert msg.startswith(f"{path}:{line}: ")
    assert "unknown key" in msg
    assert f"did you mean {wrong.rstrip(':')!r}" in msg


def test_misspelt_choice_suggests_the_valid_value(tmp_path: Path) -> None:
    msg = error_at(tmp_path, good_text(tmp_path) + "objective:\n  metric: tw1\n", "metric:")
    assert msg.startswith("objective.metric: expected one of")
    assert "did you mean 'twi'" in msg


def test_missing_required_field_points_at_its_parent(tmp_path: Path) -> None:
    text = good_text(tmp_path).replace('  port: "sim://dragonskin?seed=1"\n', "  baud: 9600\n")
    path = write(tmp_path, text)
    msg = load_error(path)
    assert msg == f"{path}:{line_of(path, 'rig:')}: rig.port: required field is missing"


def test_every_problem_is_listed_in_file_order(tmp_path: Path) -> None:
    text = (
        good_text(tmp_path)
        .replace("seed: 3", "seed: -1")
        .replace("material: dragonskin", "material: rubber")
        .replace("max_trials: 20", "max_trials: 0")
    )
    path = write(tmp_path, text)
    lines = load_error(path).splitlines()
    assert [ln.split(":")[1] for ln in lines] == [
        str(line_of(path, "material:")),
        str(line_of(path, "seed:")),
        str(line_of(path, "max_trials:")),
    ]
    assert "tentacle.material" in lines[0]
    assert "optimiser.seed: expected an integer between 0 and" in lines[1]
    assert "budget.max_trials: expected an integer between 1 and" in lines[2]


def test_duplicate_key_is_refused_with_both_lines(tmp_path: Path) -> None:
    path = write(tmp_path, good_text(tmp_path) + "budget:\n  max_trials: 5\n")
    msg = load_error(path)
    first, second = line_of(path, "budget:", 1), line_of(path, "budget:", 2)
    assert msg == f"{path}:{second}: budget: duplicate key (first given on line {first})"


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        ("name: [unclosed\n", "not valid YAML"),
        ("", "the file is empty"),
        ("- just\n- a list\n", "expected a mapping of campaign fields"),
        ("name: x\n\tbad: tab\n", "not valid YAML"),
    ],
)
def test_not_a_campaign_mapping_is_refused_clearly(
    tmp_path: Path, content: str, expected: str
) -> None:
    path = tmp_path / "c.yaml"
    path.write_text(content)
    msg = load_error(path)
    assert msg.startswith(f"{path}:")
    assert expected in msg


def test_missing_file_and_folder(tmp_path: Path) -> None:
    with pytest.raises(UserInputError, match="campaign file not found"):
        load_campaign(tmp_path / "nope.yaml")
    with pytest.raises(UserInputError, match="is a folder"):
        load_campaign(tmp_path)


def test_python_tags_are_not_constructed(tmp_path: Path) -> None:
    path = write(tmp_path, good_text(tmp_path) + "x: !!python/object/apply:os.system ['true']\n")
    assert "not valid YAML" in load_error(path)


def test_search_space_must_lie_inside_the_rig_limits(tmp_path: Path) -> None:
    text = good_text(tmp_path).replace("max: 6.0}", "max: 12.0}")
    msg = error_at(tmp_path, text, "frequency:")
    assert msg.startswith("search_space.frequency.max:")
    assert "above rig.limits.max_frequency_hz = 8 Hz" in msg


def test_range_needs_min_below_max_and_one_form(tmp_path: Path) -> None:
    path = write(tmp_path, good_text(tmp_path).replace("{min: 0.5, max: 6.0}", "{min: 5, max: 2}"))
    assert "search_space.frequency.max: expected max > min" in load_error(path)
    path = write(
        tmp_path,
        good_text(tmp_path).replace("{values: [10, 20, 30]}", "{values: [10], min: 1, max: 3}"),
    )
    assert "search_space.amplitude_deg.values: give either min/max or values" in load_error(path)


def test_grid_acquisition_needs_a_grid(tmp_path: Path) -> None:
    text = good_text(tmp_path).replace("exploration_ratio: 0.8", "acquisition: grid")
    msg = error_at(tmp_path, text, "acquisition:")
    assert msg.startswith("optimiser.acquisition:")
    grid = text.replace(
        "acquisition: grid",
        "acquisition: grid\n  sweep: {frequency_start: 1, frequency_stop: 7, frequency_step: 1,"
        " amplitude_deg: [20]}",
    )
    cfg = load_campaign(write(tmp_path, grid), check_files=False)
    # The paper's static sweep: 1 to 7 Hz at 20 deg, in order.
    assert cfg.optimiser.grid_points() == [(float(f), 20.0) for f in range(1, 8)]


def test_unquoted_clock_time_read_as_number_is_explained(tmp_path: Path) -> None:
    # YAML 1.1 reads 7:30 as the base-60 integer 450.
    path = write(tmp_path, good_text(tmp_path).replace("max_trials: 20", "stop_at: 7:30"))
    msg = load_error(path)
    assert f":{line_of(path, 'stop_at')}: budget.stop_at:" in msg
    assert "450" in msg and "quotes" in msg


def test_stop_at_is_the_next_such_clock_time() -> None:
    cfg = _cfg(budget={"stop_at": "07:30"})
    evening = dt.datetime(2026, 12, 12, 22, 0)
    assert cfg.budget.stop_at_datetime(evening) == dt.datetime(2026, 12, 13, 7, 30)
    early = dt.datetime(2026, 12, 13, 6, 0)
    assert cfg.budget.stop_at_datetime(early) == dt.datetime(2026, 12, 13, 7, 30)
    absolute = _cfg(budget={"stop_at": "2026-12-14T05:00"})
    assert absolute.budget.stop_at_datetime(evening) == dt.datetime(2026, 12, 14, 5, 0)


def test_loading_touches_nothing(tmp_path: Path) -> None:
    db = tmp_path / "r.db"
    load_campaign(write(tmp_path, good_text(tmp_path)), check_files=False)
    bad = write(tmp_path, good_text(tmp_path).replace("seed: 3", "seed: x"), "bad.yaml")
    with pytest.raises(UserInputError):
        load_campaign(bad)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.yaml", "c.yaml"]
    assert not db.exists()


def test_checkpoint_paths_resolve_relative_to_the_file(tmp_path: Path) -> None:
    sub = tmp_path / "sub"
    sub.mkdir()
    path = write(sub, good_text(tmp_path))
    with pytest.raises(UserInputError) as info:
        load_campaign(path)
    msg = str(info.value)
    assert msg == (
        f"{path}:{line_of(path, 'checkpoint:')}: estimator.checkpoint: no checkpoint file at "
        f"{sub / 'model.safetensors'}"
    )
    (sub / "model.safetensors").write_bytes(b"x")
    assert load_campaign(path).estimator_checkpoint_path() == sub / "model.safetensors"
    shipped = _cfg(estimator={"checkpoint": "dragonskin-affine"})
    assert shipped.estimator_checkpoint_path() == FROZEN_DIR / "dragonskin-affine.safetensors"


def test_ratio_unit_scales_by_f0_and_other_material_needs_f0() -> None:
    cfg = _cfg(
        tentacle={"material": "ecoflex"},
        search_space={
            "frequency": {"min": 0.2, "max": 1.0, "unit": "ratio"},
            "amplitude_deg": {"min": 5, "max": 30},
        },
    )
    lo, hi = cfg.frequency_bounds_hz
    assert lo == pytest.approx(0.2 * DEFAULT_F0_HZ["ecoflex"])
    assert hi == pytest.approx(2.7)
    with pytest.raises(UserInputError, match=r"tentacle\.f0_hz: required when material"):
        _cfg(tentacle={"material": "other"})


def test_bounds_of_an_unsorted_value_list_are_its_extremes() -> None:
    cfg = _cfg(
        search_space={
            "frequency": {"values": [2.0, 0.5, 3.0, 1.0]},
            "amplitude_deg": {"values": [20, 10, 30, 15]},
        },
    )
    assert cfg.frequency_bounds_hz == (0.5, 3.0)
    assert cfg.amplitude_bounds_deg == (10, 30)


def test_abandoned_regions() -> None:
    cfg = _cfg(
        search_space={
            "frequency": {"min": 0.5, "max": 6.0},
            "amplitude_deg": {"values": [10, 20, 30]},
            "abandoned": [
                {"frequency": {"min": 5.0}, "amplitude_deg": {"min": 30, "max": 30}},
                {"frequency": {"min": 1.0, "max": 1.0}},
            ],
        }
    )
    assert cfg.is_abandoned(5.5, 30)
    assert not cfg.is_abandoned(5.5, 20)
    assert cfg.is_abandoned(1.0, 10)
    assert not cfg.is_abandoned(1.1, 10)


def _base() -> dict:
    return {
        "name": "t",
        "tentacle": {"material": "dragonskin"},
        "rig": {"port": "sim://dragonskin"},
        "search_space": {
            "frequency": {"min": 0.5, "max": 6.0},
            "amplitude_deg": {"values": [10, 20, 30]},
        },
    }


def _cfg(**overrides: dict) -> CampaignConfig:
    import yaml

    data = _base()
    data.update(overrides)
    return parse_campaign(yaml.safe_dump(data), "<test>")


def test_hash_ignores_layout_comments_and_spelt_out_defaults(tmp_path: Path) -> None:
    a = load_campaign(write(tmp_path, good_text(tmp_path), "a.yaml"), check_files=False)
    rewritten = "# a comment\n" + good_text(tmp_path).replace(
        "{min: 0.5, max: 6.0}", "\n    min: 0.5\n    max: 6.0"
    ).replace("seed: 3", "seed: 3   # fixed\n  initial_design: 4")
    b = load_campaign(write(tmp_path, rewritten, "b.yaml"), check_files=False)
    assert config_hash(a) == config_hash(b)
    c = load_campaign(
        write(tmp_path, good_text(tmp_path).replace("seed: 3", "seed: 4"), "c2.yaml"),
        check_files=False,
    )
    assert config_hash(a) != config_hash(c)
    assert len(config_hash(a)) == 64


def test_budget_change_is_an_extension() -> None:
    old = _cfg(budget={"max_trials": 10})
    new = _cfg(budget={"max_trials": 40, "max_hours": 8}, failure_budget={"max_total": 20})
    diff = compare_configs(old, new)
    assert diff.refused == []
    assert diff.allowed == ["budget.max_hours", "budget.max_trials", "failure_budget.max_total"]
    assert diff.is_extension
    assert compare_configs(old, old).unchanged


def test_meaning_changes_are_refused_with_their_paths() -> None:
    old = _cfg()
    new = _cfg(
        search_space={
            "frequency": {"min": 0.5, "max": 5.0},
            "amplitude_deg": {"values": [10, 20, 30]},
        },
        objective={"metric": "thrust"},
        optimiser={"seed": 9},
        estimator={"checkpoint": "ecoflex-affine"},
        budget={"max_trials": 99},
    )
    diff = compare_configs(old, new)
    assert diff.refused == [
        "estimator.checkpoint",
        "objective.metric",
        "optimiser.seed",
        "search_space.frequency.max",
    ]
    assert diff.allowed == ["budget.max_trials"]
    assert not diff.is_extension
    text = diff.explain()
    assert "optimiser.seed" in text and "meaning of earlier trials" in text


@pytest.mark.parametrize(
    ("old", "new", "needle", "expected"),
    [
        # YAML's true is not the integer 1, and a quoted "3" is text, not a number.
        ("seed: 3", "seed: true", "seed:", "optimiser.seed: expected an integer between 0 and"),
        ("seed: 3", 'seed: "3"', "seed:", "optimiser.seed: expected an integer between 0 and"),
        (
            "[10, 20, 30]",
            "[10, 20, -30]",
            "amplitude_deg:",
            "search_space.amplitude_deg.values[2]: expected a number > 0, got -30",
        ),
        (
            'port: "sim://dragonskin?seed=1"',
            'port: ""',
            "port:",
            "rig.port: expected non-empty text, got ''",
        ),
        (
            "material: dragonskin",
            "material: dragonskin\n  length_mm: 0",
            "length_mm:",
            "tentacle.length_mm: expected a number > 0 and <= 5000, got 0",
        ),
    ],
)
def test_type_and_bound_messages(
    tmp_path: Path, old: str, new: str, needle: str, expected: str
) -> None:
    path = write(tmp_path, good_text(tmp_path).replace(old, new))
    msg = load_error(path)
    assert msg.startswith(f"{path}:{line_of(path, needle)}: {expected}")


def test_stop_at_with_an_offset_is_that_instant_and_without_is_local_time() -> None:
    # 2030-01-01T00:00+05:00 is 2029-12-31T19:00 UTC: 1893438000 s after the Unix epoch
    # (60 years of 365 days plus 15 leap days, less 5 hours).
    instant = (60 * 365 + 15) * 86400 - 5 * 3600
    aware = _cfg(budget={"stop_at": "2030-01-01T00:00+05:00"})
    started = dt.datetime(2029, 6, 1, 12, 0)  # the runner's clock: naive local time
    stop = aware.budget.stop_at_datetime(started)
    assert stop is not None and stop.tzinfo is None  # comparable with the runner's clock
    assert stop.timestamp() == instant  # .timestamp() reads a naive datetime as local time
    started_utc = dt.datetime(2029, 6, 1, 12, 0, tzinfo=dt.UTC)
    stop = aware.budget.stop_at_datetime(started_utc)
    assert stop is not None and stop.timestamp() == instant
    naive = _cfg(budget={"stop_at": "2030-01-01T00:00"})
    stop = naive.budget.stop_at_datetime(started_utc)
    assert stop is not None
    assert stop.timestamp() == dt.datetime(2030, 1, 1, 0, 0).timestamp()  # local midnight
