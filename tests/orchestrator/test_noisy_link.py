"""A noisy link loses scattered samples the estimate can bear (issue 14).

The validity rule (docs/protocol.md, "What counts as a valid recording") was set from a
measurement (benchmarks/recording_loss_study.py): what moves the estimate is a long run of
lost samples, not a few percent of scattered ones. The truths here are the twin's: its
ground truth for each trial, and its own samples for each one the driver kept.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import pytest

from drivers.rig import RigSettings, SerialRig
from drivers.sim.twin import Twin
from orchestrator.campaign.runner import open_rig, run_file
from orchestrator.config import parse_campaign
from orchestrator.console.display import CampaignDisplay
from orchestrator.errors import UserInputError
from tests.testing.campaign import campaign_yaml, final_attempts, line_of, rows
from tests.testing.sim_rig import SEED, TRIAL, WAVE, assert_samples_are_the_twins, calibration

REPO = Path(__file__).resolve().parents[2]
NOISY = "sim://dragonskin?seed=1&garbage=0.001&drop=0.002"
# The estimator's own goal on the twin (docs/estimator.md, "TWI and tip deflection from the
# estimated shape"): within 0.05 of the true TWI and 5% of the true tip deflection. The dry
# run's trials are short (6 measured cycles at 500 Hz), and at its slowest corner (f/f0 0.1,
# 10 deg) the estimate misses 5% by itself, on a clean link as on this one (trial 15:
# 2.638 deg clean, 2.640 deg here, truth 2.799 deg: -5.8%), so the tip is held to 7%.
TWI_TOLERANCE = 0.05
TIP_TOLERANCE = 0.07


@pytest.mark.slow
def test_dry_run_on_a_noisy_link_completes_its_budget_near_the_twins_truth(
    tmp_path: Path,
) -> None:
    text = (REPO / "campaigns" / "dry-run.yaml").read_text(encoding="utf-8")
    assert 'port: "sim://dragonskin?seed=1"' in text
    text = text.replace('port: "sim://dragonskin?seed=1"', f'port: "{NOISY}"')
    path = tmp_path / "noisy.yaml"
    path.write_text(text + f'database: "sqlite:///{tmp_path / "r.db"}"\n', encoding="utf-8")
    with open(os.devnull, "w") as sink:
        outcome = run_file(path, display=CampaignDisplay(stream=sink, live=False))
    assert outcome.exit_code == 0, outcome.stop_reason
    assert "budget reached: 16 trials" in outcome.stop_reason
    trials = final_attempts(tmp_path / "r.db")
    assert len(trials) == 16 and {r["status"] for r in trials} == {"completed"}
    attempts = rows(tmp_path / "r.db")
    # The link really was noisy: about 2.6% of the 26-byte frames fail their CRC, plus 0.2%
    # dropped: more than the 2% the old rule allowed, in most trials.
    assert all(r["crc_errors"] > 0 for r in attempts)
    fractions = [r["frames_dropped"] / r["frames_expected"] for r in attempts]
    assert sum(f > 0.02 for f in fractions) > len(fractions) / 2
    lost = sum(r["frames_dropped"] for r in attempts) / sum(r["frames_expected"] for r in attempts)
    assert 0.02 < lost < 0.04
    for r in trials:
        assert abs(r["twi"] - r["truth_twi"]) <= TWI_TOLERANCE, r["idx"]
        tip, truth_tip = r["tip_deflection_rad"], r["truth_tip_deflection_rad"]
        assert abs(tip - truth_tip) <= TIP_TOLERANCE * abs(truth_tip), (r["idx"], tip, truth_tip)


def test_a_long_gap_is_refused_where_the_same_loss_scattered_is_not() -> None:
    twin = Twin.from_preset("dragonskin", seed=SEED)
    reference = twin.run_waveform(WAVE, 1000.0, TRIAL)

    def record(stall_s: float) -> object:
        # A silence shorter than the stall timeout: its samples are lost in one run.
        url = f"sim://dragonskin?seed={SEED}&stall_after=0.5&stall_for={stall_s}"
        with SerialRig(url, calibration(twin), settings=RigSettings()) as rig:
            return rig.run(WAVE, trial_index=TRIAL)

    at_limit, beyond = record(0.02), record(0.05)  # 20 and 50 samples in a row at 1 kHz
    assert at_limit.quality.frames_dropped == 20 and at_limit.quality.valid
    q = beyond.quality
    assert q.frames_dropped == 50 and q.frames_dropped / q.frames_expected < 0.10
    assert not q.valid and q.stalls == 0
    assert q.reasons == ("50 samples in a row lost (50 ms > max_gap_s 20 ms)",)
    for rec in (at_limit, beyond):
        assert_samples_are_the_twins(rec, reference, twin)  # lost, never changed


def _campaign(fraction: float) -> str:
    return campaign_yaml(
        bare=True,
        name="rule",
        rig={
            "port": "sim://dragonskin?seed=1",
            "recording": {"max_dropped_fraction": fraction, "max_gap_s": 0.005},
        },
        search_space={"frequency": {"min": 0.1, "max": 1.5, "unit": "ratio"}},
    )


def test_the_rule_comes_from_the_campaign_file() -> None:
    config = parse_campaign(_campaign(0.05), "rule.yaml")
    rig = open_rig(config)
    try:
        assert rig.settings.max_dropped_fraction == 0.05
        assert math.isclose(rig.settings.max_gap_s, 0.005)
    finally:
        rig.close()
    text = _campaign(1.5)
    line = line_of(text, "max_dropped_fraction")
    with pytest.raises(UserInputError, match=rf"rule\.yaml:{line}: rig\.recording\.max_dropped_fr"):
        parse_campaign(text, "rule.yaml")
