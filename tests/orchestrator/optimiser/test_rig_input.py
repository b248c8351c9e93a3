"""The rig as a categorical input of the model (campaign ``rigs.differ``, issue 18).

Independent truths: rigs whose landscapes are known in closed form (one the other plus a known
constant; two bumps at known places), the mixed kernel written out in numpy from the fitted
hyperparameters (Rasmussen's predictive equations), the closed form of Gaussian conditioning
with the prior posterior's covariances from gpytorch, the invariance of a categorical input
under renaming, and, with the rig not an input, the proposal made without the rig keywords.
"""

from __future__ import annotations

import contextlib
import json
import math
from collections.abc import Iterator
from pathlib import Path

import gpytorch
import numpy as np
import pytest
import scipy.linalg
import torch

from orchestrator.optimiser import Observation, Proposer, SearchSpace, Setting
from orchestrator.optimiser import model as gp
from orchestrator.optimiser.pending import believe
from orchestrator.optimiser.predictive import CachedPosterior
from orchestrator.optimiser.rigs_model import build_rig_gp

OFFSET = 0.8  # rig B = rig A + OFFSET, in test (a)


def g(x: np.ndarray) -> np.ndarray:
    """Rig A's landscape on the unit box (a bump, peak 1 at (0.3, 0.6))."""
    return np.exp(-(((x[:, 0] - 0.3) / 0.3) ** 2) - ((x[:, 1] - 0.6) / 0.5) ** 2)


@contextlib.contextmanager
def _exact() -> Iterator[None]:
    # The machine's cores are shared; exact Cholesky solves as in a proposal.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with gpytorch.settings.max_cholesky_size(10**6):
            yield
    finally:
        torch.set_num_threads(threads)


@pytest.fixture(autouse=True)
def _one_thread() -> Iterator[None]:
    with _exact():
        yield


def _offset_data() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """20 settings measured on rig A (code 0), 5 others on rig B (code 1), noiseless."""
    rng = np.random.default_rng(0)
    xa, xb = rng.random((20, 2)), rng.random((5, 2))
    x = np.vstack([np.hstack([xa, np.zeros((20, 1))]), np.hstack([xb, np.ones((5, 1))])])
    return x, np.concatenate([g(xa), g(xb) + OFFSET]), xa, xb


@pytest.fixture(scope="module")
def offset_model() -> tuple[gp.SingleTaskGP, np.ndarray, np.ndarray]:
    x, y, _, _ = _offset_data()
    with _exact():  # a module fixture is set up before the per-test one
        model, _ = gp.fit(x, y, build=build_rig_gp)
    return model, x, y


def test_a_rig_offset_is_learnt_where_only_the_other_rig_measured(offset_model) -> None:
    model, x, y = offset_model
    _, _, xa, _ = _offset_data()
    at_b = CachedPosterior(model, rig_code=1.0).mean_and_variance(torch.as_tensor(xa))[0]
    at_a = CachedPosterior(model, rig_code=0.0).mean_and_variance(torch.as_tensor(xa))[0]
    shared, _ = gp.fit(x[:, :2], y)  # the rigs taken for one instrument
    one = CachedPosterior(shared).mean_and_variance(torch.as_tensor(xa))[0]
    err_b = np.abs(at_b.detach().numpy() - (g(xa) + OFFSET))
    err_a = np.abs(at_a.detach().numpy() - g(xa))
    err_shared = np.abs(one.detach().numpy() - (g(xa) + OFFSET))
    # Measured: rig B's worst error at rig A's 20 settings 0.0025, rig A's 0.0010; the shared
    # model's smallest 0.39 (it splits the offset, mostly towards the 20 rig-A points).
    assert err_b.max() < OFFSET / 16
    assert err_a.max() < OFFSET / 16
    assert err_shared.min() > OFFSET / 3


def test_the_ei_incumbent_is_the_best_mean_at_the_observed_settings_on_the_target_rig(
    offset_model,
) -> None:
    from orchestrator.optimiser import acquisition as acq
    from orchestrator.optimiser.pending import excluding

    model, x, _ = offset_model
    best_g = float(g(x[:, :2]).max())  # the truth at the 25 observed settings
    for code, offset in ((0.0, 0.0), (1.0, OFFSET)):
        raw = acq.make("ei_plus", CachedPosterior(model, rig_code=code))
        assert float(raw.best_f) == pytest.approx(best_g + offset, abs=0.02)
        # With a pending trial (believed at rig B, at rig A's best setting) the incumbent is
        # still taken from the observed model at the target rig.
        believer = believe(model, np.hstack([x[np.argmax(g(x[:, :2])), :2], [1.0]])[None, :])
        wrapped = acq.make("ei_plus", CachedPosterior(believer, rig_code=code))
        excluding(wrapped, SPACE, [Setting(2.0, 20.0)], model, code)
        assert float(wrapped.best_f) == float(raw.best_f)


def _mixed_kernel(model: gp.SingleTaskGP, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """s1 (M1 + s_c exp(-d / l_c1)) + s2 M2 exp(-d / l_c2), from the fitted values."""
    hp = gp.hyperparameters(model)["kernel"]
    sum_, prod = "kernels.0", "kernels.1"

    def matern52(ls: list[float]) -> np.ndarray:
        r = np.sqrt((((a[:, None, :2] - b[None, :, :2]) / np.asarray(ls)) ** 2).sum(-1))
        return (1 + math.sqrt(5) * r + 5 * r**2 / 3) * np.exp(-math.sqrt(5) * r)

    differ = (a[:, None, 2] != b[None, :, 2]).astype(float)
    cat1 = np.exp(-differ / hp[f"{sum_}.base_kernel.kernels.1.base_kernel"]["lengthscale"][0])
    cat2 = np.exp(-differ / hp[f"{prod}.base_kernel.kernels.1"]["lengthscale"][0])
    s_c = hp[f"{sum_}.base_kernel.kernels.1"]["outputscale"]
    m1 = matern52(hp[f"{sum_}.base_kernel.kernels.0"]["lengthscale"])
    m2 = matern52(hp[f"{prod}.base_kernel.kernels.0"]["lengthscale"])
    return hp[sum_]["outputscale"] * (m1 + s_c * cat1) + hp[prod]["outputscale"] * m2 * cat2


@pytest.mark.parametrize("factor", [1.0, 25.0])
def test_the_cached_posterior_at_a_rig_is_the_textbook_predictive(offset_model, factor) -> None:
    model, x, y = offset_model
    xs = np.random.default_rng(5).random((30, 2))
    mean, var = CachedPosterior(model, factor, rig_code=1.0).mean_and_variance(
        torch.as_tensor(xs).unsqueeze(-2)
    )
    xs3 = np.hstack([xs, np.ones((30, 1))])
    noise = float(model.likelihood.noise.detach().reshape(-1)[0])
    c = float(model.mean_module.constant.detach())
    mu, sd = y.mean(), y.std(ddof=1)  # BoTorch's Standardize
    cho = scipy.linalg.cho_factor(factor * _mixed_kernel(model, x, x) + noise * np.eye(len(x)))
    ks = factor * _mixed_kernel(model, xs3, x)
    ref_mean = mu + sd * (c + ks @ scipy.linalg.cho_solve(cho, (y - mu) / sd - c))
    prior = factor * np.diag(_mixed_kernel(model, xs3, xs3))
    ref_var = sd**2 * (prior - np.einsum("ij,ji->i", ks, scipy.linalg.cho_solve(cho, ks.T)))
    np.testing.assert_allclose(mean.detach().numpy().reshape(-1), ref_mean, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(var.detach().numpy().reshape(-1), ref_var, rtol=1e-5, atol=1e-10)


def test_the_believer_on_the_rig_model_is_gaussian_conditioning(offset_model) -> None:
    model, _, _ = offset_model
    rng = np.random.default_rng(7)
    x_p = np.array([[0.45, 0.2, 1.0]])  # pending on rig B
    probe_x = rng.random((6, 2))
    probe = np.vstack(
        [x_p, np.hstack([probe_x, np.zeros((6, 1))]), np.hstack([probe_x, np.ones((6, 1))])]
    )
    pt = torch.as_tensor(probe)
    with torch.no_grad():
        before = model.posterior(pt)
        mean0 = before.mean.squeeze(-1)
        cov0 = before.distribution.covariance_matrix  # latent f, outcome units
        believer = believe(model, x_p)
        after = believer.posterior(pt)
        mean1, var1 = after.mean.squeeze(-1), after.variance.squeeze(-1)
        cached = CachedPosterior(believer, rig_code=1.0).mean_and_variance(pt[7:, :2])[1]
    noise = gp.noise_std(model) ** 2
    # Conditioning on y_p = mean(x_p) with noise s2 moves no mean; var(x) - c(x)^2/(v_p + s2).
    v_p, c = cov0[0, 0], cov0[:, 0]
    expected = torch.diagonal(cov0) - c**2 / (v_p + noise)
    assert torch.allclose(mean1, mean0, rtol=1e-9, atol=1e-9)
    assert torch.allclose(var1, expected, rtol=1e-6, atol=1e-12)
    assert torch.allclose(cached, expected[7:], rtol=1e-6, atol=1e-12)
    # The pending point is at rig B: rig A's variance at the same setting shrinks less.
    same_on_a = torch.as_tensor([[0.45, 0.2, 0.0]])
    with torch.no_grad():
        shrink_a = model.posterior(same_on_a).variance - believer.posterior(same_on_a).variance
    assert float(var1[0]) < float(v_p) and float(shrink_a) < float(v_p - var1[0])


# ---------------------------------------------------------------- through the proposer
SPACE = SearchSpace.from_config(frequency={"min": 1.0, "max": 5.0}, amplitude={"min": 5, "max": 30})
OPTIMA = {"a": (2.0, 12.0), "b": (4.0, 24.0)}  # Hz, degrees


def bump(rig: str, f: float, a: float) -> float:
    f0, a0 = OPTIMA[rig]
    return math.exp(-(((f - f0) / 1.0) ** 2) - ((a - a0) / 7.0) ** 2)


def two_bumps() -> list[Observation]:
    rng = np.random.default_rng(0)
    out = []
    for rig in ("a", "b"):
        for u, v in rng.random((14, 2)):
            f, a = 1 + 4 * u, 5 + 25 * v
            out.append(Observation(f, a, bump(rig, f, a), rig=rig))
    return out


@pytest.mark.parametrize("acquisition", ["ei_plus", "ucb"])
def test_each_rig_is_proposed_a_setting_near_its_own_optimum(acquisition: str) -> None:
    history = two_bumps()  # 14 random settings on each rig
    # UCB with beta 0: the rig's posterior mean's maximiser, the model's best guess.
    proposer = Proposer(SPACE, acquisition=acquisition, seed=0, ucb_beta=0.0, rig_input=True)
    for rig, other in (("a", "b"), ("b", "a")):
        p = proposer.propose(history, rig=rig)
        s = p.setting
        # "Near": inside the rig's own bump at over half height (within 0.83 Hz and 5.8 deg
        # of its optimum on each axis alone): EI still explores, and 14 points leave the
        # posterior mean's peak off the true one. The bumps are 2 Hz and 12 deg apart: the
        # other rig's value there is under 0.05. Measured: ei_plus 0.67 on rig a, 0.98 on
        # rig b; ucb 0.75 and 0.97; the other rig's value below 0.003.
        assert p.phase == "model" and p.hyperparameters["rigs"]["rig"] == rig
        assert bump(rig, s.frequency_hz, s.amplitude_deg) > 0.5, (rig, s)
        assert bump(other, s.frequency_hz, s.amplitude_deg) < 0.05, (rig, s)


def test_without_the_rig_input_the_rig_keywords_change_nothing() -> None:
    plain = [Observation(o.frequency_hz, o.amplitude_deg, o.value) for o in two_bumps()]
    running = [Setting(2.5, 15.0)]
    for acquisition in ("ei_plus", "ucb"):
        proposer = Proposer(SPACE, acquisition=acquisition, seed=4)
        reference = proposer.propose(plain, pending=running).decision()
        given = proposer.propose(two_bumps(), pending=running, pending_rigs=["a"], rig="b")
        odd = proposer.propose(two_bumps(), pending=running, pending_rigs=[None, 3], rig=None)
        assert given.decision() == reference and odd.decision() == reference
        assert "rigs" not in reference["hyperparameters"]


def test_a_rig_model_proposal_is_re_derived_from_its_inputs_and_warm_start() -> None:
    history = two_bumps()
    proposer = Proposer(SPACE, seed=2, rig_input=True)
    first = proposer.propose(history, pending=[Setting(2.0, 12.0)], pending_rigs=["b"], rig="a")
    stored = json.loads(json.dumps(first.hyperparameters))  # as the store keeps it
    assert stored["rigs"] == {"names": ["a", "b"], "rig": "a", "rig_code": 0}
    again = proposer.propose(history, pending=[Setting(2.0, 12.0)], pending_rigs=["b"], rig="a")
    assert again.decision() == first.decision()
    # The raw parameters load back bit for bit into a fresh rig model.
    x = np.array([[0.1, 0.2, 0.0], [0.5, 0.5, 1.0], [0.9, 0.1, 0.0]])
    fresh = build_rig_gp(x, np.array([0.0, 1.0, 2.0]))
    assert gp.load_hyperparameters(fresh, stored["objective"])
    assert gp.hyperparameters(fresh)["raw"] == first.hyperparameters["objective"]["raw"]
    warm = proposer.propose(history, stored, rig="b")
    assert warm.decision() == proposer.propose(history, stored, rig="b").decision()


def test_renaming_the_rigs_changes_no_number() -> None:
    # A categorical input sees only which rigs are the same: swapping the names' sort order
    # (a, b -> z, y) must leave the proposal unchanged but for the names it records.
    history = two_bumps()
    renamed = [
        Observation(o.frequency_hz, o.amplitude_deg, o.value, rig={"a": "z", "b": "y"}[o.rig])
        for o in history
        if o.rig is not None
    ]
    proposer = Proposer(SPACE, seed=1, rig_input=True)
    one = proposer.propose(history, rig="b").decision()
    two = proposer.propose(renamed, rig="y").decision()
    assert one.pop("setting") == two.pop("setting")
    assert one["posterior_mean"] == pytest.approx(two["posterior_mean"], rel=1e-9)
    assert one["posterior_std"] == pytest.approx(two["posterior_std"], rel=1e-9)
    assert two["hyperparameters"]["rigs"] == {"names": ["y", "z"], "rig": "y", "rig_code": 0}


def test_a_trial_without_a_recorded_rig_is_a_rig_of_its_own() -> None:
    history = [*two_bumps(), Observation(3.0, 18.0, 0.4)]  # rig None
    p = Proposer(SPACE, seed=0, rig_input=True).propose(
        history, pending=[Setting(1.5, 9.0)], pending_rigs=[None], rig="new"
    )
    assert p.phase == "model"
    assert p.hyperparameters["rigs"] == {
        "names": [None, "a", "b", "new"],
        "rig": "new",
        "rig_code": 3,
    }


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({}, "rig .*the rig the proposal is for"),
        ({"rig": ""}, "rig .*non-empty str"),
        ({"rig": 3}, "rig .*got 3"),
        ({"rig": "a", "pending": [Setting(2, 10)]}, "pending_rigs must give the rig of each"),
        ({"rig": "a", "pending": [Setting(2, 10)], "pending_rigs": []}, "one rig per pending"),
        ({"rig": "a", "pending": [Setting(2, 10)], "pending_rigs": "a"}, "one rig per pending"),
        ({"rig": "a", "pending": [Setting(2, 10)], "pending_rigs": [7]}, r"pending_rigs\[0\]"),
    ],
)
def test_bad_rig_arguments_are_refused_clearly(kwargs: dict, message: str) -> None:
    proposer = Proposer(SPACE, rig_input=True)
    for history in ([], two_bumps()):  # the initial design as the model phase
        with pytest.raises(ValueError, match=message):
            proposer.propose(history, **kwargs)


def test_a_rig_that_is_not_a_name_is_refused_with_its_place() -> None:
    history = [*two_bumps(), Observation(3.0, 18.0, 0.4, rig=5)]  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"history\[28\]\.rig must be a worker name"):
        Proposer(SPACE, rig_input=True).propose(history, rig="a")
    with pytest.raises(ValueError, match=r"the rig model takes \(n, 3\) inputs"):
        build_rig_gp(np.zeros((4, 2)), np.zeros(4))


def test_the_campaign_setting_reaches_the_proposer() -> None:
    from orchestrator.campaign.setup import build_proposer
    from orchestrator.config import load_campaign
    from orchestrator.config.rigs import RigsConfig

    config = load_campaign(Path(__file__).parents[3] / "campaigns" / "dry-run.yaml")
    assert build_proposer(config).rig_input is False
    differ = config.model_copy(update={"rigs": RigsConfig(differ=True)})
    assert build_proposer(differ).rig_input is True
