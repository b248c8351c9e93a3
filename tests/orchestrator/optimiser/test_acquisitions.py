"""The acquisitions' registry: one module per acquisition, and proposals unchanged by it.

The recorded proposals below were produced by the code before the registry (the
``if name == ...`` switch in orchestrator/optimiser/acquisition.py, commit 0a29996): the
histories of this file run through ``Proposer(..., seed=7)`` (``seed=0`` for the clustered
one) on that commit, ``Proposal.decision()`` printed with ``json.dumps``, and copied here.
JSON prints a float's shortest round-trip repr; they are compared to one part in a million
(another machine's BLAS moves the last digits: ``SAME`` below).
"""

from __future__ import annotations

import math
import pkgutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from orchestrator.optimiser import Observation, Proposer, SearchSpace, Setting
from orchestrator.optimiser import acquisitions as registry

ROOT = Path(__file__).resolve().parents[3]

# (frequency_hz, amplitude_deg, acquisition_value, posterior_mean, posterior_std, retries)
Recorded = tuple[float, float, float | None, float | None, float | None, int]

# Without and with one pending setting (2 Hz, 20 deg), on the speed-limited box space.
SPREAD: dict[tuple[str, int], Recorded] = {
    ("ei_plus", 0): (
        2.157854239718181,
        17.426113295296382,
        0.06487553337407152,
        0.844067584261418,
        0.06717618785845958,
        0,
    ),
    ("ei_plus", 1): (
        2.1828916793668993,
        16.991008902200885,
        0.06053222266699672,
        0.8456713788886714,
        0.040861060645089,
        0,
    ),
    ("ei_per_second_plus", 0): (
        2.200549397651131,
        17.449083844488126,
        0.011538146961711631,
        0.8450108506962912,
        0.06147824176962472,
        0,
    ),
    ("ei_per_second_plus", 1): (
        2.216518458045158,
        17.057715558593635,
        0.010883590535653884,
        0.845667426618269,
        0.036535194567974494,
        0,
    ),
    ("log_ei", 0): (
        2.157854239718181,
        17.426113295296382,
        -2.7352847159642315,
        0.844067584261418,
        0.06717618785845958,
        0,
    ),
    ("log_ei", 1): (
        2.1828916793668993,
        16.991008902200885,
        -2.8045794496635494,
        0.8456713788886714,
        0.040861060645089,
        0,
    ),
    ("ucb", 0): (
        2.0874353877979415,
        20.192794747698237,
        0.9684642158899506,
        0.7817634075508455,
        0.1320174076295911,
        0,
    ),
    ("ucb", 1): (
        2.047340678287328,
        15.864957542170355,
        0.9225368487623734,
        0.8249270150040868,
        0.06902057536097603,
        0,
    ),
    ("random", 0): (3.006122794683746, 5.341593494481845, None, None, None, 0),
    ("random", 1): (3.006122794683746, 5.341593494481845, None, None, None, 0),
    ("grid", 0): (1.0, 5.0, None, None, None, 0),
    ("grid", 1): (1.0, 5.0, None, None, None, 0),
}
# The over-exploitation rule fires (one retry) on a history clustered at the optimum.
CLUSTERED: dict[str, Recorded] = {
    "ei_plus": (
        1.6986549716438266,
        30.0,
        0.0359505795479735,
        0.5856710495131368,
        0.07316676964465961,
        1,
    ),
    "ei_per_second_plus": (
        2.8736749770622243,
        16.912538171494298,
        0.005764848016022162,
        0.5744114304772514,
        0.06655180299088957,
        1,
    ),
}


def bump(f: float, a: float) -> float:
    return math.exp(-(((f - 2.0) / 1.2) ** 2) - ((a - 20.0) / 15.0) ** 2)


def spread_history() -> list[Observation]:
    rng = np.random.default_rng(26)
    pts = zip(rng.uniform(1.0, 4.0, 8), rng.uniform(5.0, 25.0, 8), strict=True)
    out = []
    for f, a in pts:
        f, a = float(f), float(a)
        value = bump(f, a) + float(rng.normal(0, 0.02))
        out.append(Observation(f, a, value, duration_s=12.0 / f))
    return out


def clustered_history() -> list[Observation]:
    rng = np.random.default_rng(5)
    out = [
        Observation(float(f), float(a), bump(f, a) + float(rng.normal(0, 0.02)), duration_s=12 / f)
        for f in np.linspace(1, 5, 4)
        for a in np.linspace(5, 30, 4)
    ]
    for _ in range(20):
        f = 2.0 + float(rng.normal(0, 0.05))
        a = 20.0 + float(rng.normal(0, 0.3))
        out.append(Observation(f, a, bump(f, a) + float(rng.normal(0, 0.02)), duration_s=12 / f))
    return out


def recorded(proposer: Proposer, history: list[Observation], pending: list[Setting]) -> Recorded:
    p = proposer.propose(history, pending=pending).decision()
    s = p["setting"]
    return (
        s["frequency_hz"],
        s["amplitude_deg"],
        p.get("acquisition_value"),
        p.get("posterior_mean"),
        p.get("posterior_std"),
        p.get("overexploit_retries"),
    )


# The recorded numbers are one machine's: another CPU's BLAS sums in another order, which
# moves an L-BFGS-B end point by about 1e-8 relative (seen: 5e-8 on the setting of a plus
# rule retry, 3e-8 on a posterior std). A different decision moves them by 1e-3 or more.
SAME = 1e-6


def assert_same_decision(got: Recorded, want: Recorded) -> None:
    """The same setting and values to ``SAME`` (relative), the same number of retries."""
    assert got[5] == want[5]
    for g, w in zip(got[:5], want[:5], strict=True):
        assert (g is None) == (w is None), (got, want)
        if g is not None and w is not None:
            assert g == pytest.approx(w, rel=SAME, abs=1e-12), (got, want)


@pytest.mark.parametrize(("name", "n_pending"), list(SPREAD))
def test_each_acquisition_proposes_what_the_switch_before_the_registry_did(
    name: str, n_pending: int
) -> None:
    space = SearchSpace.from_config(
        frequency={"min": 1.0, "max": 5.0}, amplitude={"min": 5, "max": 30}, max_speed_deg_s=400.0
    )
    pending = [Setting(2.0, 20.0)][:n_pending]
    got = recorded(Proposer(space, acquisition=name, seed=7), spread_history(), pending)
    assert_same_decision(got, SPREAD[name, n_pending])


@pytest.mark.parametrize("name", list(CLUSTERED))
def test_the_overexploitation_retries_are_unchanged_by_the_registry(name: str) -> None:
    space = SearchSpace.from_config(
        frequency={"min": 1.0, "max": 5.0}, amplitude={"min": 5, "max": 30}
    )
    got = recorded(Proposer(space, acquisition=name, seed=0), clustered_history(), [])
    assert_same_decision(got, CLUSTERED[name])


def test_the_registry_names_each_acquisition_module_and_its_one_class() -> None:
    modules = {
        m.name for m in pkgutil.iter_modules(registry.__path__) if not m.name.startswith("_")
    }
    assert modules == set(registry.MODEL_ACQUISITIONS)
    for name in registry.MODEL_ACQUISITIONS:
        cls = registry.load(name)
        assert issubclass(cls, registry.ModelAcquisition)
        assert cls.name == name
    with pytest.raises(ValueError, match=r"acquisition must be one of .*got 'grid'"):
        registry.load("grid")  # a phase of the proposer, not a model acquisition


def test_the_campaign_file_allows_the_registered_names_without_loading_torch() -> None:
    code = (
        "import sys, typing\n"
        "from orchestrator.config.schema import OptimiserConfig\n"
        "print(typing.get_args(OptimiserConfig.model_fields['acquisition'].annotation))\n"
        "print([m for m in ('torch', 'botorch', 'gpytorch') if m in sys.modules])\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.splitlines()
    # The names docs/campaign-file.md and docs/optimiser.md list, in the order they list them.
    assert out[0] == repr(
        ("ei_plus", "ei_per_second_plus", "log_ei", "ucb", "qlognehvi", "qlognei", "random", "grid")
    )
    assert out[1] == "[]"
