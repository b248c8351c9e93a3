"""One checkpoint lookup for the campaign file and the estimator commands (estimators.shipped)."""

from __future__ import annotations

from pathlib import Path

import pytest

from estimators.shipped import checkpoint_path, find_checkpoint, shipped_names
from orchestrator.config import resolve_checkpoint

SHIPPED = Path(__file__).resolve().parents[2] / "estimators" / "frozen"


def test_the_four_shipped_names() -> None:
    assert shipped_names() == [
        "dragonskin-affine",
        "dragonskin-polynomial",
        "ecoflex-affine",
        "ecoflex-polynomial",
    ]


def test_a_bare_name_is_shipped_even_with_a_file_of_that_name_here(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "dragonskin-affine").write_text("not a checkpoint")
    assert find_checkpoint("dragonskin-affine") == SHIPPED / "dragonskin-affine.safetensors"
    # The file is still reachable, spelt as a path.
    assert find_checkpoint("./dragonskin-affine") == Path("./dragonskin-affine")


def test_paths_are_relative_to_the_given_folder(tmp_path: Path) -> None:
    assert checkpoint_path("m.safetensors", tmp_path) == tmp_path / "m.safetensors"
    assert checkpoint_path("sub\\m", tmp_path) == tmp_path / "sub\\m"  # a path, not a name
    assert checkpoint_path(tmp_path / "abs.safetensors", Path("/elsewhere")) == (
        tmp_path / "abs.safetensors"
    )
    assert checkpoint_path("m.safetensors") == Path("m.safetensors")


def test_campaign_and_estimator_resolve_alike(tmp_path: Path) -> None:
    campaign = tmp_path / "c.yaml"
    for spec in ("ecoflex-polynomial", "models/x.safetensors", "/abs/x.safetensors"):
        assert resolve_checkpoint(spec, campaign) == checkpoint_path(spec, tmp_path)
    assert resolve_checkpoint("m.safetensors", None) == Path("m.safetensors")


def test_missing_checkpoints_are_named(tmp_path: Path) -> None:
    with pytest.raises(
        ValueError,
        match=r"dragonskin-afine: no shipped estimator .*"
        r"dragonskin-affine, dragonskin-polynomial",
    ):
        find_checkpoint("dragonskin-afine")
    with pytest.raises(ValueError, match="no such checkpoint file"):
        find_checkpoint(tmp_path / "absent.safetensors")
