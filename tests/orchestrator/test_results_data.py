"""What the results commands compute from stored trials, checked against known values: the
moving average against MATLAB's movmean, rescoring against the original scores kept, the
posterior against a known smooth objective, and how continuous amplitudes are grouped.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from orchestrator.reports.write import moving_average
from orchestrator.store import Store
from tests.testing.cli import run, run_json
from tests.testing.figure_data import TWIN_YAML, recording


def test_moving_average_matches_matlab_movmean() -> None:
    # MATLAB documentation, movmean: A = [4 8 6 -1 -2 -3 -1 3 4 5]; movmean(A, 3).
    a = [4, 8, 6, -1, -2, -3, -1, 3, 4, 5]
    expected = [6, 6, 4.3333, 1, -2, -2, -0.3333, 2, 4, 4.5]
    assert moving_average(a, 3) == pytest.approx(expected, abs=1e-4)
    # Even k: MATLAB centres the window on the current and previous elements (k/2 before,
    # k/2 - 1 after); movmean(A, 4) worked out by hand from that rule.
    expected4 = [6, 6, 4.25, 2.75, 0, -1.75, -0.75, 0.75, 2.75, 4]
    assert moving_average(a, 4) == pytest.approx(expected4, abs=1e-12)
    with pytest.raises(ValueError, match="NaN"):
        moving_average([1.0, float("nan")])


@pytest.mark.slow
def test_rescore_keeps_the_originals(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("estimators.metrics")
    from estimators.estimator import FrozenEstimator
    from estimators.metrics import score_trial
    from estimators.training import train_estimator
    from tests.testing.estimator_data import make_dataset, small_training

    tiny = small_training(1, 4)
    ckpt = tmp_path / "other.safetensors"
    train_estimator([make_dataset(6.0, seed=5)], tiny, progress=False).estimator.save(ckpt)
    est = FrozenEstimator.load(ckpt)
    path = tmp_path / "r.db"
    recs = [recording(f, 20.0, i, None) for i, f in enumerate((1.0, 2.0))]
    with Store.open(f"sqlite:///{path}") as store:
        c = store.create_campaign("twin-run", TWIN_YAML, "a" * 64, "0.1.0")
        for i, rec in enumerate(recs):
            tid = store.begin_trial(c.id, i, rec.waveform.frequency_hz, 20.0, None, None)
            store.finish_trial(
                tid,
                "completed",
                recording=rec,
                scores={"twi": 0.9, "tip_deflection_rad": 0.5, "thrust_mean_n": 0.04},
                objective=0.9,
                estimator_hash="original",
            )
    for _ in range(2):  # re-running replaces the rescore, never the original
        doc = run_json(
            capsys, "results", "rescore", "twin-run", "--estimator", str(ckpt), "--db", str(path)
        )
    assert doc["estimator_hash"] == est.content_hash
    assert [t["index"] for t in doc["trials"]] == [0, 1]
    with Store.open(f"sqlite:///{path}", create=False) as store:
        cid = store.get_campaign("twin-run").id
        trials = store.trials(cid)
        rescores = store.rescores(cid)
    assert [(t.twi, t.objective, t.estimator_hash) for t in trials] == [(0.9, 0.9, "original")] * 2
    assert len(rescores) == 2 and {r.estimator_hash for r in rescores} == {est.content_hash}
    for rec, r in zip(recs, rescores, strict=True):
        # The new scores are what the other estimator gives on the recording as it was taken.
        shape = est.estimate(rec)
        w = rec.waveform
        expected = score_trial(
            shape, rec.t_s, rec.thrust_n, w.frequency_hz, w.warmup_cycles, w.measured_cycles
        )
        assert r.twi == pytest.approx(expected.twi, rel=1e-12)
        assert r.tip_deflection_rad == pytest.approx(expected.tip_deflection_rad, rel=1e-12)
        assert r.objective == pytest.approx(expected.twi, rel=1e-12)  # the campaign's metric
    # The table: each trial's original and new TWI, 3 significant digits, none cut.
    code, out, err = run(
        capsys, "results", "rescore", "twin-run", "--estimator", str(ckpt), "--db", str(path)
    )
    assert code == 0, err
    assert "…" not in out
    for r in rescores:
        assert f"{r.twi:.3g}" in out


@pytest.mark.slow
def test_posterior_reproduces_a_known_smooth_objective(tmp_path: Path) -> None:
    from orchestrator.config import parse_campaign
    from orchestrator.reports.write import posterior_grid

    cfg = parse_campaign(
        TWIN_YAML.replace("{min: 0.5, max: 5.0}", "{min: 1.0, max: 3.0}").replace(
            "{values: [10, 20, 30]}", "{min: 10, max: 30}"
        )
    )

    def truth(f: float, a: float) -> float:
        return 1.0 - (f - 2.0) ** 2 - ((a - 20.0) / 10.0) ** 2

    with Store.open(f"sqlite:///{tmp_path / 'p.db'}") as store:
        c = store.create_campaign("p", TWIN_YAML, "h", "0.1.0")
        k = 0
        for f in np.linspace(1.0, 3.0, 5):
            for a in np.linspace(10.0, 30.0, 5):
                tid = store.begin_trial(c.id, k, float(f), float(a), None, None)
                store.finish_trial(tid, "completed", objective=truth(f, a))
                k += 1
        trials = store.trials(c.id)
    post = posterior_grid(trials, cfg, n=21)
    assert post is not None
    ff, aa, mean = post["frequency_hz"], post["amplitude_deg"], post["mean"]
    assert ff[0, 0] == 1.0 and ff[0, -1] == 3.0 and aa[0, 0] == 10.0 and aa[-1, 0] == 30.0
    # Between and at the trials the posterior mean follows the function it was fitted to.
    expected = 1.0 - (ff - 2.0) ** 2 - ((aa - 20.0) / 10.0) ** 2
    assert np.max(np.abs(mean - expected)) < 0.1
    assert mean[10, 10] == pytest.approx(1.0, abs=0.05)  # the peak at (2 Hz, 20 deg)
    assert np.all(post["std"] >= 0)


def test_continuous_amplitudes_are_binned_into_at_most_six_series() -> None:
    from orchestrator.reports.write import amplitude_groups

    assert list(amplitude_groups([10, 20, 20, 30])) == [10.0, 20.0, 20.0, 30.0]
    a = np.random.default_rng(3).uniform(5.0, 30.0, 60)
    labels = amplitude_groups(a)
    groups = np.unique(labels)
    assert 2 <= groups.size <= 6
    for g in groups:  # each label is the mean amplitude of the trials it groups
        assert a[labels == g].mean() == pytest.approx(g, abs=0.05)
    # Bins do not overlap: sorted by amplitude, the labels never go back down.
    order = np.argsort(a)
    assert np.all(np.diff(labels[order]) >= 0)
