"""Every YAML block in README.md and docs/*.md is checked by the loader it documents.

A reader copies these blocks: a campaign file (top-level ``name``) must pass the campaign
loader (``tentacle check`` without the checkpoint file, which only the reader has), and a
camera calibration (``root_px``) the calibration loader. A YAML block of any other kind fails
this test until it is given a loader here, so no block goes unchecked.

docs/campaign-file.md's defaults table is compared with the schema's defaults both ways, and
its speed-limit example is run through ``tentacle check`` against the closed form.
"""

from __future__ import annotations

import json
import re
import types
import typing
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from pydantic import BaseModel

ROOT = Path(__file__).resolve().parent.parent
DOCUMENTS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
FENCE = re.compile(r"^```(?P<info>[^\n`]*)\n(?P<body>.*?)^```\s*$", re.M | re.S)


def yaml_blocks() -> list[tuple[str, str]]:
    """(``file:line``, text) of every fenced block whose language is yaml/yml."""
    found = []
    for doc in DOCUMENTS:
        text = doc.read_text(encoding="utf-8")
        for m in FENCE.finditer(text):
            if m.group("info").strip().split(" ")[0].lower() in ("yaml", "yml"):
                line = text.count("\n", 0, m.start()) + 1
                found.append((f"{doc.relative_to(ROOT)}:{line}", m.group("body")))
    return found


BLOCKS = yaml_blocks()


def campaign_keys() -> set[str]:
    """The top-level keys of a campaign file."""
    from orchestrator.config import CampaignConfig

    return set(CampaignConfig.model_fields)


def test_the_docs_hold_campaign_files_to_check() -> None:
    kinds = [yaml.safe_load(body) for _, body in BLOCKS]
    campaigns = [k for k in kinds if isinstance(k, dict) and "name" in k]
    assert len(campaigns) >= 2  # docs/campaign-file.md and docs/quickstart-real-rig.md


@pytest.mark.parametrize(("where", "body"), BLOCKS, ids=[w for w, _ in BLOCKS])
def test_yaml_block_passes_its_loader(where: str, body: str, tmp_path: Path) -> None:
    data = yaml.safe_load(body)
    assert isinstance(data, dict), f"{where}: not a YAML mapping"
    if "waves" in data or "random" in data:  # a `tentacle rig record` plan
        from orchestrator.config.record_plan import load_plan

        path = tmp_path / "plan.yaml"
        path.write_text(body, encoding="utf-8")
        assert load_plan(path).name == data["name"]
    elif "name" in data:
        from orchestrator.config import load_campaign

        path = tmp_path / "campaign.yaml"
        path.write_text(body, encoding="utf-8")
        config = load_campaign(path, check_files=False)  # UserInputError names the problem
        assert config.name == data["name"]
    elif "root_px" in data:
        import cv2

        from estimators.video.calibration import load_calibration

        if data.get("background"):  # the reader's own image of the empty tank
            cv2.imwrite(str(tmp_path / data["background"]), np.zeros((720, 1280), np.uint8))
        path = tmp_path / "calibration.yaml"
        path.write_text(body, encoding="utf-8")
        calibration = load_calibration(path)
        assert calibration.root_px == tuple(data["root_px"])
    elif set(data) <= campaign_keys():
        # A fragment of a campaign file (say, its `alerts:` block): grafted onto the shipped
        # dry run, the whole must pass the loader.
        from orchestrator.config import load_campaign

        whole = yaml.safe_load((ROOT / "campaigns" / "dry-run.yaml").read_text(encoding="utf-8"))
        whole.update(data)
        path = tmp_path / "campaign.yaml"
        path.write_text(yaml.safe_dump(whole), encoding="utf-8")
        config = load_campaign(path, check_files=False)
        for key in data:
            assert getattr(config, key) is not None, f"{where}: {key} was not read"
    else:
        pytest.fail(f"{where}: a YAML block this test has no loader for (keys {sorted(data)})")


# --------------------------------------------------------------- docs/campaign-file.md

CAMPAIGN_FILE_MD = ROOT / "docs" / "campaign-file.md"
DEFAULT_ROW = re.compile(r"^\| `(?P<key>[\w.]+)` \| (?P<default>[^|]+?) \|", re.M)


def _submodel(annotation: Any) -> type[BaseModel] | None:
    """The pydantic model a field holds (``X`` or ``X | None``), else None."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        models = [a for a in typing.get_args(annotation) if isinstance(a, type)]
        models = [a for a in models if issubclass(a, BaseModel)]
        if len(models) == 1:
            return models[0]
    return None


def schema_defaults(model: type[BaseModel], prefix: str = "") -> dict[str, Any]:
    """Every optional key of the campaign schema (dotted path) and its default; a block that
    is a model is walked into, and an optional block (default none) is listed and walked."""
    out: dict[str, Any] = {}
    for name, field in model.model_fields.items():
        path = prefix + name
        sub = _submodel(field.annotation)
        default = None if field.is_required() else field.get_default(call_default_factory=True)
        if sub is not None and (field.is_required() or isinstance(default, BaseModel)):
            out.update(schema_defaults(sub, path + "."))
        elif sub is not None:
            out[path] = default
            out.update(schema_defaults(sub, path + "."))
        elif not field.is_required():
            out[path] = default
    return out


def documented_defaults() -> dict[str, Any]:
    """The defaults table of docs/campaign-file.md: key -> value (``none``: None)."""
    text = CAMPAIGN_FILE_MD.read_text(encoding="utf-8")
    rows = {}
    for m in DEFAULT_ROW.finditer(text):
        cell = m.group("default").strip()
        rows[m.group("key")] = None if cell == "none" else yaml.safe_load(cell.strip("`"))
    return rows


def test_the_documented_defaults_are_the_schemas_both_ways() -> None:
    from orchestrator.config import CampaignConfig

    documented = documented_defaults()
    schema = schema_defaults(CampaignConfig)
    assert sorted(set(schema) - set(documented)) == [], "keys with a default the table lacks"
    assert sorted(set(documented) - set(schema)) == [], "rows for keys the schema lacks"
    wrong = {k: (v, schema[k]) for k, v in documented.items() if v != schema[k]}
    assert wrong == {}, "key: (documented, schema default)"
    # Issue 25: the budget's time limits are off unless given.
    assert documented["budget.max_hours"] is None and documented["budget.stop_at"] is None


def _section(text: str, heading: str) -> str:
    start = text.index(f"\n## {heading}\n")
    end = text.find("\n## ", start + 1)
    return text[start : end if end > 0 else None]


def test_the_speed_limit_example_does_what_the_docs_say(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from tests.testing.cli import run

    section = _section(CAMPAIGN_FILE_MD.read_text(encoding="utf-8"), "What the speed limit takes")
    (block,) = [m.group("body") for m in FENCE.finditer(section) if m.group("info") == "yaml"]
    said = re.search(r'"(the speed limit 4\*A\*f <= [^"]+)"', section, re.S)
    assert said is not None, "the section quotes what check prints"
    dry_run = ROOT / "campaigns" / "dry-run.yaml"
    whole = yaml.safe_load(dry_run.read_text(encoding="utf-8"))
    whole.update(yaml.safe_load(block))
    path = tmp_path / "slow-servo.yaml"
    path.write_text(yaml.safe_dump(whole), encoding="utf-8")

    # Closed form: values A on [f0, f1] Hz; at each A the share above v / (4 A) goes.
    f0, f1 = 0.1 * 3.2, 1.5 * 3.2
    v = whole["rig"]["limits"]["max_speed_deg_s"]
    amplitudes = whole["search_space"]["amplitude_deg"]["values"]
    removed = np.mean([np.clip((f1 - max(v / (4 * a), f0)) / (f1 - f0), 0, 1) for a in amplitudes])
    code, out, err = run(capsys, "check", str(path), "--json")
    assert code == 0, err
    assert json.loads(out)["speed_limit_removes_fraction"] == pytest.approx(removed, abs=1e-9)
    code, out, err = run(capsys, "check", str(path))
    assert code == 0, err
    assert " ".join(said.group(1).split()) in " ".join((out + err).split())
    assert f"{100 * removed:.1f}%" in said.group(1)
    # The shipped dry run itself: 4 x 30 deg x 4.8 Hz = 576 deg/s < 720 deg/s, nothing goes.
    code, out, err = run(capsys, "check", str(dry_run), "--json")
    assert code == 0, err
    assert 4 * max(amplitudes) * f1 < 720
    assert json.loads(out)["speed_limit_removes_fraction"] == 0.0


def test_the_readme_lists_every_shipped_campaign() -> None:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = _section(text, "Running a campaign")
    table = section[: section.index("\n\n", section.index("| file |"))]
    listed = set(re.findall(r"`campaigns/([\w.-]+\.yaml)`", table))
    assert listed == {p.name for p in (ROOT / "campaigns").glob("*.yaml")}
