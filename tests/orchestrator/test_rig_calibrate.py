"""``tentacle rig calibrate`` recovers the twin's own calibration on ``sim://`` and on the
compiled firmware under ``simavr://`` (issue 29).

The truth is the twin's parameters, never the calibrate code's output: the load cell's
counts per newton (``Twin.calibration``, which the simulated firmware and the simavr plant
both stream through), the servo's potentiometer as the simavr plant wires it (0.5 V at
-90 deg, 4.5 V at +90 deg on a 5 V, 10-bit ADC), the servo model reaching its goal at rest,
and the tentacle's first bending mode in water, solved here from the twin's linearised mass
and stiffness matrices (scipy's generalised eigenproblem). Tolerances (docs/firmware.md,
section 3): counts per newton within 2.5 %; servo gain within 0.5 % (sim) and 1 % (simavr),
offset within 0.2 deg; POT_COUNTS within 2 counts of the plant's wiring; f0 between 0.95
and 1.15 times the first mode in water (the response's peak lies above the undamped mode).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from drivers.sim.twin import Twin
from tests.testing.cli import run, run_json
from tests.testing.cosim import require_simavr
from tests.testing.rig_truth import F0_RATIO, first_mode_in_water_hz, plant_pot_counts

TWIN = Twin.from_preset("dragonskin")


def check_recovered(steps: dict[str, Any], *, gain_tol: float) -> None:
    load = steps["load"]
    assert load["route"] == "simulator thrust"
    truth_cpn = TWIN.calibration.load.counts_per_newton
    assert load["counts_per_newton"] == pytest.approx(truth_cpn, rel=0.025)
    servo = steps["servo"]
    assert servo["gain"] == pytest.approx(1.0, abs=gain_tol)
    assert abs(servo["offset_deg"]) < 0.2
    ratio = steps["f0"]["f0_hz"] / first_mode_in_water_hz(TWIN)
    assert F0_RATIO[0] <= ratio <= F0_RATIO[1], ratio


def test_calibrate_on_the_twin_recovers_its_calibration(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    file = tmp_path / "cal.yaml"
    doc = run_json(
        capsys, "rig", "calibrate", "sim://dragonskin?seed=2", "--yes", "--file", str(file)
    )
    steps = doc["steps"]
    check_recovered(steps, gain_tol=0.005)
    pressure = steps["pressure"]
    assert pressure["adc_bits"] == TWIN.calibration.pressure.adc_bits
    # White noise and the ADC's rounding (a uniform error of one count): 0.031 kPa at 12 bits.
    q = TWIN.calibration.pressure.kpa_per_count
    expected = math.hypot(TWIN.params.pressure_noise_kpa, q / math.sqrt(12.0))
    assert all(v == pytest.approx(expected, rel=0.25) for v in pressure["noise_kpa"])
    assert all(abs(v - TWIN.params.atmospheric_kpa) < 3.0 for v in pressure["zero_kpa"])
    # The file: keyed by the rig's identity, dated, the raw data beside it.
    rigs = yaml.safe_load(file.read_text(encoding="utf-8"))["rigs"]
    (key,) = rigs
    assert key == doc["identity"] and "tentacle-sim-fw" in key and "12-bit ADC" in key
    assert rigs[key]["steps"]["load"]["counts_per_newton"] == steps["load"]["counts_per_newton"]
    assert rigs[key]["date"].startswith("20")
    with np.load(tmp_path / "cal.npz", allow_pickle=False) as raw:
        assert raw["f0_sweep_kpa_per_rad"].shape == (len(steps["f0"]["frequencies_hz"]), 3)


def test_calibrate_on_the_compiled_firmware_recovers_the_twins_calibration(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    require_simavr()
    file = tmp_path / "cal.yaml"
    doc = run_json(
        capsys,
        "rig",
        "calibrate",
        "simavr://dragonskin?seed=1",
        "--yes",
        "--pot-counts",
        "102,921",  # firmware/src/config.h
        "--file",
        str(file),
    )
    steps = doc["steps"]
    assert steps["pressure"]["adc_bits"] == 10  # from IDENTIFY: the firmware's ADC_BITS
    check_recovered(steps, gain_tol=0.01)
    low, high = plant_pot_counts()
    suggested = steps["servo"]["pot_counts_suggested"]
    assert abs(suggested[0] - low) <= 2 and abs(suggested[1] - high) <= 2


def test_a_mass_on_a_simulator_and_an_unknown_step_are_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    file = tmp_path / "cal.yaml"
    code, _, err = run(capsys, "rig", "calibrate", "sim://dragonskin", "--yes", "--mass-g", "200")
    assert code == 2 and "--mass-g" in err and "no hung mass" in err and "Traceback" not in err
    code, _, err = run(capsys, "rig", "calibrate", "sim://dragonskin", "--step", "zero")
    assert code == 2 and "'zero' is not a step" in err
    code, _, err = run(capsys, "rig", "calibrate", "/dev/null-rig", "--yes", "--step", "load")
    assert code == 2 and "--mass-g: needed" in err
    assert not file.exists()
    file.write_text("rigs: [unclosed", encoding="utf-8")
    code, _, err = run(capsys, "rig", "calibrate", "sim://dragonskin", "--yes", "--file", str(file))
    assert code == 2 and "--file:" in err and "not a calibration file" in err
    assert file.read_text(encoding="utf-8") == "rigs: [unclosed"  # left as it was
