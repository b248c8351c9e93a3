"""The ``tentacle estimator`` commands, through the CLI's own entry point."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from estimators.dataset import save_dataset
from orchestrator.cli import main
from tests.testing.cli import run_tentacle
from tests.testing.estimator_data import make_dataset


def _tentacle(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    """Run ``tentacle estimator ARGS`` in-process; returns (exit status, stdout, stderr)."""
    capsys.readouterr()
    with pytest.raises(SystemExit) as exit_info:
        main(["estimator", *args])
    out, err = capsys.readouterr()
    code = exit_info.value.code
    return (0 if code is None else int(code)), out, err


def _train_one_epoch(
    capsys: pytest.CaptureFixture[str], workdir: Path, out: Path, *extra: str
) -> tuple[int, str, str]:
    """``tentacle estimator train train.npz --out OUT --epochs 1 --json EXTRA...``."""
    return _tentacle(
        capsys,
        "train",
        str(workdir / "train.npz"),
        "--out",
        str(out),
        "--epochs",
        "1",
        "--json",
        *extra,
    )


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("cli")
    save_dataset(make_dataset(12.0, seed=1), d / "train.npz")
    save_dataset(make_dataset(6.0, seed=2), d / "test.npz")
    return d


@pytest.fixture()
def trained(workdir: Path, capsys: pytest.CaptureFixture[str]) -> dict[str, object]:
    ckpt = workdir / "est.safetensors"
    if not ckpt.exists():
        code, out, err = _train_one_epoch(capsys, workdir, ckpt)
        assert code == 0, err
        (workdir / "train.json").write_text(out)
    return json.loads((workdir / "train.json").read_text())


def test_train_writes_a_checkpoint_and_one_json_document(
    workdir: Path, trained: dict[str, object]
) -> None:
    assert (workdir / "est.safetensors").is_file()
    assert trained["epochs"] == 1 and len(str(trained["content_hash"])) == 64


def test_train_with_the_shipped_recipe_records_it(
    workdir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from estimators.estimator import FrozenEstimator

    ckpt = workdir / "shipped-recipe.safetensors"
    code, out, err = _train_one_epoch(capsys, workdir, ckpt, "--recipe", "shipped")
    assert code == 0, err
    assert json.loads(out)["epochs"] == 1
    recipe = FrozenEstimator.load(ckpt).metadata["training"]["recipe"]
    assert (recipe["optimizer"], recipe["batch_size"], recipe["epochs"]) == ("adam", 32, 1)


def test_info_and_evaluate_json(
    workdir: Path, trained: dict[str, object], capsys: pytest.CaptureFixture[str]
) -> None:
    ckpt = str(workdir / "est.safetensors")
    code, out, err = _tentacle(capsys, "info", ckpt, "--json")
    assert code == 0, err
    info = json.loads(out)
    assert info["content_hash"] == trained["content_hash"]
    assert info["output_model"] == "affine" and info["channels"] == ["p1", "p2", "p3"]
    code, out, err = _tentacle(
        capsys, "evaluate", ckpt, str(workdir / "test.npz"), "--compare", ckpt, "--json"
    )
    assert code == 0, err
    row = json.loads(out)["estimators"][ckpt]
    assert set(row) >= {"nrmse_seg1", "nrmse_seg2", "abs_tip_error_mean_mm", "rel_tip_error"}
    assert 0 < row["nrmse_seg1"] < 1


def test_bad_input_exits_2_with_a_message(
    workdir: Path, trained: dict[str, object], capsys: pytest.CaptureFixture[str]
) -> None:
    ckpt = str(workdir / "est.safetensors")
    code, _, err = _tentacle(capsys, "evaluate", ckpt, str(workdir / "missing.npz"))
    assert code == 2 and "missing.npz" in err
    for option, value in (("--model", "spline"), ("--recipe", "fancy")):
        code, _, err = _tentacle(
            capsys,
            "train",
            str(workdir / "train.npz"),
            "--out",
            str(workdir / "x.safetensors"),
            option,
            value,
        )
        assert code == 2 and option in err
    assert not (workdir / "x.safetensors").exists()
    blob = bytearray((workdir / "est.safetensors").read_bytes())
    blob[-5] ^= 0xFF
    (workdir / "tampered.safetensors").write_bytes(bytes(blob))
    code, _, err = _tentacle(capsys, "info", str(workdir / "tampered.safetensors"))
    assert code == 2 and "hash mismatch" in err


@pytest.mark.slow
def test_console_entry_point_prints_only_json(workdir: Path, trained: dict[str, object]) -> None:
    r = run_tentacle("estimator", "info", "est.safetensors", "--json", cwd=workdir, timeout=120)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["content_hash"] == trained["content_hash"]
