"""``results compare`` on the twin: a regret curve that never rises, each twin optimum
computed once, and a progress bar while it is computed.

Independent truths: the regret of the truly best trial so far, computed here from the
stored true values and the given optimum; the number of settings of a discrete search
space (each simulated once: counted on the twin's own ``true_metrics``); the twin's truth
at those settings from a fresh twin; a real pseudo-terminal 40 columns wide.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from orchestrator.reports.figure_style import FigureOptions, pyplot
from orchestrator.store import Store
from tests.testing.cli import on_terminal
from tests.testing.figure_data import add_campaign, campaign_yaml, compared_runs

OPTIMUM_RAD = 0.5
# (f Hz, A deg, measured tip rad, true tip rad): trial 1 measures best but is truly worse
# than trial 0, so the regret of the best *measured* trial rises after trial 1.
NOISY = [(1.0, 20.0, 0.30, 0.35), (2.0, 20.0, 0.32, 0.25), (3.0, 20.0, 0.31, 0.40)]
NOISY += [(4.0, 20.0, 0.40, 0.38), (5.0, 20.0, 0.39, 0.45)]
DISCRETE = {"frequency": {"values": [0.8, 1.0], "unit": "ratio"}, "amplitude_deg": {"values": [20]}}


def test_the_regret_drawn_never_rises_where_the_best_measured_trials_does(tmp_path: Path) -> None:
    from orchestrator.reports.compare import comparison
    from orchestrator.reports.compare_figure import comparison_figure

    db = tmp_path / "noisy.db"
    with Store.open(f"sqlite:///{db}") as store:
        add_campaign(store, "noisy", NOISY)
        add_campaign(store, "other", NOISY[:3])
    runs = compared_runs(db, "noisy", "other")
    doc = comparison(runs, optimum=OPTIMUM_RAD)
    # The truth, from the inputs: the optimum minus the best true value so far, in degrees.
    expected = [
        math.degrees(OPTIMUM_RAD - max(t for *_, t in NOISY[: k + 1])) for k in range(len(NOISY))
    ]
    measured_best = [max(NOISY[: k + 1], key=lambda s: s[2])[3] for k in range(len(NOISY))]
    rising = [math.degrees(OPTIMUM_RAD - t) for t in measured_best]
    assert np.diff(rising).max() > 0  # the data do make the old curve rise
    noisy = doc["campaigns"][0]["trials"]
    assert [math.degrees(t["true_best_regret"]) for t in noisy] == pytest.approx(expected)
    assert [math.degrees(t["regret"]) for t in noisy] == pytest.approx(rising)
    fig = comparison_figure(doc, runs, FigureOptions())
    try:
        (regret_ax,) = [ax for ax in fig.axes if ax.get_label() == "regret"]
        curves = [line for line in regret_ax.get_lines() if len(line.get_ydata()) == len(NOISY)]
        solid = [line for line in curves if line.get_linestyle() != ":"]
        dotted = [line for line in curves if line.get_linestyle() == ":"]
        # Campaign "noisy" is drawn first; its solid curve is the one a reader reads.
        assert list(solid[0].get_ydata()) == pytest.approx(expected)
        assert np.all(np.diff(solid[0].get_ydata()) <= 0)
        assert list(dotted[0].get_ydata()) == pytest.approx(rising)
        legend = " ".join(t.get_text() for t in fig.legends[0].get_texts())
        assert "truly best trial so far" in legend and "best measured trial" in legend
    finally:
        pyplot().close(fig)


@pytest.fixture
def two_seeds(tmp_path: Path) -> Path:
    """Two campaigns of one twin preset, seeds 1 and 2, over a space of two settings."""
    db = tmp_path / "seeds.db"
    with Store.open(f"sqlite:///{db}") as store:
        for seed in (1, 2):
            name = f"seed-{seed}"
            yaml_text = campaign_yaml(name, seed=seed, space=DISCRETE)
            add_campaign(store, name, [(2.56, 20.0, 0.3, 0.31), (3.2, 20.0, 0.35, 0.36)], yaml_text)
    return db


def test_two_seeds_of_a_preset_share_one_optimum_each_setting_simulated_once(
    two_seeds: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from drivers.sim.twin import Twin
    from orchestrator.commands.results_compare import _twin_optima

    fresh = Twin.from_preset("dragonskin")
    f0 = fresh.params.f0_hz
    truth = [
        fresh.true_metrics(r * f0, math.radians(20.0), warmup_cycles=1, measured_cycles=2)[
            "tip_deflection"
        ]
        for r in (0.8, 1.0)
    ]
    calls: list[tuple[float, float]] = []
    simulate = Twin.true_metrics

    def counted(self: Twin, frequency_hz: float, amplitude_rad: float, **kw: Any) -> Any:
        calls.append((frequency_hz, amplitude_rad))
        return simulate(self, frequency_hz, amplitude_rad, **kw)

    monkeypatch.setattr(Twin, "true_metrics", counted)
    runs = compared_runs(two_seeds, "seed-1", "seed-2")
    _twin_optima(runs)
    assert len(calls) == 2  # the space's two settings, once each, for both campaigns
    assert runs[0].optimum == runs[1].optimum
    assert runs[0].optimum is not None
    assert runs[0].optimum["objective"] == pytest.approx(max(truth), rel=1e-12)


@pytest.mark.slow
def test_compare_shows_a_progress_bar_on_a_terminal(two_seeds: Path) -> None:
    _, shown = on_terminal(
        40, "results", "compare", "seed-1", "seed-2", "--db", str(two_seeds), cwd=two_seeds.parent
    )
    flat = re.sub(r"\s+", " ", shown)
    assert "twin optimum" in flat, shown  # the task's description
    assert re.search(r"\b[0-2]/2\b", flat), shown  # and how many of its simulations are done


@pytest.mark.slow
def test_compare_says_what_it_computes_when_stderr_is_no_terminal(
    two_seeds: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from tests.testing.cli import run

    code, out, err = run(capsys, "results", "compare", "seed-1", "seed-2", "--db", str(two_seeds))
    assert code == 0, err
    flat = " ".join(err.split())
    # One line for the one optimum the two seeds share: two settings to simulate.
    assert flat.count("computing the twin optimum (dragonskin): up to 2 twin simulations") == 1
    assert "seed-1" in out and "seed-2" in out
