"""A short campaign on the compiled firmware (``simavr://``) scored against the twin's truth.

The same 3-trial campaign runs twice through the unchanged runner, driver, estimator and
store: on ``sim://`` (the Python firmware, 12-bit ADC) and on ``simavr://`` (the ELF under
libsimavr: 10-bit ADC, HX711 at 80 Hz, servo driven by the firmware's pulses). The truth is
the twin's own (the motion the plant actually played), so each trial's TWI and tip
deflection error is measured independently of the estimator; the compiled firmware must
score as closely as the simulated one does (docs/firmware.md states the numbers).
"""

from __future__ import annotations

import os
import sqlite3
from pathlib import Path

import pytest

from drivers.sim.twin import Twin
from tests.testing.campaign import campaign_yaml
from tests.testing.cosim import require_simavr

SEED = 3
# Measured on 2026-12-16 (docs/firmware.md, section 9), largest of the three trials: TWI
# error 0.017 on sim://, 0.016 and 0.029 on simavr:// (two runs); tip deflection 1.0 % and
# 1.2 %. Both devices are held to the estimator's documented accuracy.
TWI_TOL = 0.04  # the estimator's own TWI bound (docs/estimator.md: 0.038)
TIP_REL_TOL = 0.05  # and its tip-deflection bound, 5 %


def run_campaign(folder: Path, kind: str, port: str, bits: int) -> list[dict[str, object]]:
    from orchestrator.campaign.runner import run_file
    from orchestrator.console.display import CampaignDisplay

    twin = Twin.from_preset("dragonskin", seed=SEED)
    db = folder / f"{kind}.db"
    path = folder / f"{kind}.yaml"
    text = campaign_yaml(
        name=f"cosim-{kind}",
        rig={
            "port": port,
            "baud": 1000000,
            "sample_rate_hz": 1000,
            "calibration": {
                "pressure": {"adc_bits": bits},
                "load": {"offset_counts": twin.load_offset_counts},
            },
            "timeouts": {"read_s": 2.0},
        },
        search_space={
            "frequency": {"values": [0.6, 0.9, 1.2], "unit": "ratio"},
            "amplitude_deg": {"values": [20]},
        },
        protocol={"tare": False, "measured_cycles": 3},
        budget={"max_trials": 3},
        failure_budget={"max_consecutive": 3, "max_total": 6, "retries": 2},
        database=f"sqlite:///{db}",
    )
    path.write_text(text, encoding="utf-8")
    with open(os.devnull, "w") as sink:
        outcome = run_file(path, display=CampaignDisplay(stream=sink, live=False))
    assert outcome.exit_code == 0, outcome.stop_reason
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    con.row_factory = sqlite3.Row
    try:
        return [dict(r) for r in con.execute('SELECT * FROM trials ORDER BY "index", attempt')]
    finally:
        con.close()


def errors(rows: list[dict[str, object]]) -> tuple[list[float], list[float]]:
    twi = [abs(float(r["twi"]) - float(r["truth_twi"])) for r in rows]  # type: ignore[arg-type]
    tip = [
        abs(float(r["tip_deflection_rad"]) / float(r["truth_tip_deflection_rad"]) - 1.0)  # type: ignore[arg-type]
        for r in rows
    ]
    return twi, tip


@pytest.mark.slow
@pytest.mark.timeout(900)  # two campaigns; the co-simulation is real time (or slower, if starved)
def test_a_campaign_on_the_compiled_firmware_scores_like_the_simulated_one(
    tmp_path: Path,
) -> None:
    require_simavr()
    sim = run_campaign(tmp_path, "sim", f"sim://dragonskin?seed={SEED}", 12)
    avr = run_campaign(tmp_path, "simavr", f"simavr://dragonskin?seed={SEED}", 10)
    for rows in (sim, avr):
        assert [r["status"] for r in rows] == ["completed"] * 3
        assert all(r["quality_valid"] == 1 and r["truth_twi"] is not None for r in rows)
    # The same proposals on both devices: the initial design depends on the seed only.
    assert [r["frequency_hz"] for r in avr] == [r["frequency_hz"] for r in sim]
    sim_twi, sim_tip = errors(sim)
    avr_twi, avr_tip = errors(avr)
    print(f"TWI error sim {sim_twi} simavr {avr_twi}; tip rel error sim {sim_tip} simavr {avr_tip}")
    assert max(sim_twi) <= TWI_TOL and max(avr_twi) <= TWI_TOL
    assert max(sim_tip) <= TIP_REL_TOL and max(avr_tip) <= TIP_REL_TOL
