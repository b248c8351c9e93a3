"""``check --rig`` and ``run`` with ``rig.calibration_file`` and with the device's ADC width
(issue 29).

Truths: the load cell converts as newton = counts / counts_per_newton, so a file holding
twice the scale halves the thrust's spread on the same simulated stream (same seed); the
compiled firmware's ADC is 10 bits (firmware/src/config.h's ADC_BITS), so the quickstart's
campaign (no adc_bits) must pass ``check --rig`` on it, and a file stating 12 must be refused
as a calibration error, not as a cable fault.
"""

from __future__ import annotations

import datetime as dt
import json
from pathlib import Path
from typing import Any

import pytest

from drivers.sim.twin import Twin
from orchestrator import calibration_file
from tests.testing.campaign import write_campaign
from tests.testing.cli import run
from tests.testing.cosim import require_simavr

SIM_IDENTITY = "tentacle-sim-fw 2.0 | protocol 2 | 12-bit ADC | 2000 Hz | p1,p2,p3"
CPN = Twin.from_preset("dragonskin").calibration.load.counts_per_newton


def a_file(path: Path, identity: str, cpn: float, days_old: float) -> None:
    when = dt.datetime.now(dt.UTC) - dt.timedelta(days=days_old)
    steps = {"load": {"route": "simulator thrust", "counts_per_newton": cpn}}
    calibration_file.write(path, identity, "sim://dragonskin", steps, {}, now=when)


def check_rig(capsys: pytest.CaptureFixture[str], path: Path) -> tuple[int, dict[str, Any], str]:
    code, out, err = run(capsys, "check", str(path), "--rig", "--json")
    return code, json.loads(out), err


def test_the_campaign_takes_the_load_scale_from_the_file_and_warns_when_it_is_old(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    plain = write_campaign(tmp_path, file="plain.yaml")
    code, doc, err = check_rig(capsys, plain)
    assert code == 0 and "warning:" not in err
    spread = doc["rig"]["thrust_n_std"]
    a_file(tmp_path / "cal.yaml", SIM_IDENTITY, 2 * CPN, days_old=1)
    fresh = write_campaign(tmp_path, file="fresh.yaml", rig={"calibration_file": "cal.yaml"})
    code, doc, err = check_rig(capsys, fresh)
    assert code == 0 and "warning:" not in err
    assert doc["rig"]["thrust_n_std"] == pytest.approx(spread / 2, rel=1e-3)
    a_file(tmp_path / "old.yaml", SIM_IDENTITY, CPN, days_old=45)
    old = write_campaign(tmp_path, file="old.yaml.campaign", rig={"calibration_file": "old.yaml"})
    code, _, err = check_rig(capsys, old)
    assert code == 0 and "warning: rig.calibration_file:" in err and "45 days old" in err
    a_file(tmp_path / "other.yaml", "another board | protocol 1", CPN, days_old=1)
    other = write_campaign(tmp_path, file="other.c.yaml", rig={"calibration_file": "other.yaml"})
    code, _, err = check_rig(capsys, other)
    assert code == 0 and "no calibration for this rig" in err and "another board" in err


def test_the_reference_firmware_passes_without_adc_bits_and_a_wrong_width_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    require_simavr()
    rig = {"port": "simavr://dragonskin?seed=1", "timeouts": {"read_s": 2.0}}
    plain = write_campaign(tmp_path, file="plain.yaml", rig=rig)
    code, doc, err = check_rig(capsys, plain)
    assert code == 0, err
    assert "10-bit ADC" in doc["rig"]["identity"]
    stated = {**rig, "calibration": {"pressure": {"adc_bits": 12}}}
    wrong = write_campaign(tmp_path, file="wrong.yaml", rig=stated)
    code, _, err = run(capsys, "check", str(wrong), "--rig")
    assert code == 2 and "Traceback" not in err
    assert "rig.calibration" in err and "10 bits" in err and "adc_bits 12" in err
    assert "cable" not in err
