"""Every YAML block in README.md and docs/*.md is checked by the loader it documents.

A reader copies these blocks: a campaign file (top-level ``name``) must pass the campaign
loader (``tentacle check`` without the checkpoint file, which only the reader has), and a
camera calibration (``root_px``) the calibration loader. A YAML block of any other kind fails
this test until it is given a loader here, so no block goes unchecked.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import yaml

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
    if "name" in data:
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
