"""Fig. 5d from the store: the first standing and traveling COD modes of the lowest- and the
highest-TWI trial, in the campaign's TWI field, against closed forms.

A standing wave in alpha (one shape times cos wt) has no traveling part; a traveling wave
(two orthogonal shapes of equal norm in quadrature) has no standing part and its traveling
part's two quadrature shapes are those two shapes (up to a common rotation and the mode's
normalisation).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from orchestrator.config import parse_campaign
from orchestrator.reports.modes import pick_low_high, plot_modes, trial_modes
from orchestrator.store import Store
from tests.testing.campaign import campaign_yaml

CAMPAIGN = campaign_yaml(
    bare=True,
    name="modes",
    rig={"port": "sim://dragonskin?seed=1"},
    search_space={"frequency": {"min": 0.5, "max": 2.0}, "amplitude_deg": {"values": [20]}},
    protocol={"warmup_cycles": 1, "measured_cycles": 3},
    twi={"field": "angle", "frame": "root"},
)
F_HZ = 1.0
T = np.arange(400) / 100.0  # four whole cycles at 100 Hz
S = np.linspace(0.0, 1.0, 50)


class Shape:
    """Affine coordinates whose root-frame alpha = q1 s + q2 s^2/2 is the wave asked for."""

    def __init__(self, traveling: bool) -> None:
        w = 2 * np.pi * F_HZ * T
        q1 = 0.5 * np.cos(w)
        q2 = (0.8 * np.sin(w)) if traveling else np.zeros_like(w)
        self.t_s, self.coords = T, np.stack([q1, q2], axis=1)
        self.base_angle_rad = 0.3 * np.sin(w)  # the root frame ignores it
        self.model, self.length_m = "affine", 0.22


@pytest.fixture
def store(tmp_path: Path):
    with Store.open(f"sqlite:///{tmp_path / 'm.db'}") as s:
        cid = s.create_campaign("modes", CAMPAIGN, "h", "0").id
        for i, (traveling, twi) in enumerate(((False, 0.0), (True, 0.9))):
            tid = s.begin_trial(cid, i, F_HZ, 20.0, None, None)
            s.finish_trial(tid, "completed", shape=Shape(traveling), scores={"twi": twi})
        yield s


def test_the_standing_and_the_traveling_trials_decompose_as_their_closed_forms(store) -> None:
    config = parse_campaign(CAMPAIGN, "modes.yaml")
    trials = store.trials(store.get_campaign("modes").id)
    low, high = pick_low_high(trials)
    assert (low.index, high.index) == (0, 1)
    still = trial_modes(store, low, config)
    assert still.twi == pytest.approx(0.0, abs=1e-9)
    assert np.abs(still.traveling).max() == pytest.approx(0.0, abs=1e-9)
    shape = S / np.linalg.norm(S)  # the standing part is the (unit) shape s itself
    assert np.abs(still.standing) == pytest.approx(np.abs(shape), abs=1e-9)
    wave = trial_modes(store, high, config)
    # Shapes s and s^2/2 are not orthogonal, so the traveling trial's TWI is the
    # singular-value ratio of [0.5 s, 0.4 s^2] (the wave's two quadrature shapes).
    sv = np.linalg.svd(np.stack((0.5 * S, 0.4 * S * S), axis=1), compute_uv=False)
    assert wave.twi == pytest.approx(sv[1] / sv[0], abs=1e-9)
    a, b = np.linalg.norm(wave.standing + wave.traveling[0]), np.linalg.norm(wave.traveling[1])
    assert b / a == pytest.approx(sv[1] / sv[0], abs=1e-9)


def test_plot_modes_writes_a_png(store, tmp_path: Path) -> None:
    config = parse_campaign(CAMPAIGN, "modes.yaml")
    trials = store.trials(store.get_campaign("modes").id)
    path = plot_modes(store, trials, config, tmp_path / "fig5d.png")
    assert path is not None and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
