"""The share of the search space the servo speed limit removes, against independent truths.

Truths: scipy's adaptive quadrature of the feasible region's width (the constraint itself,
not the closed form's logarithm), a brute-force count on a fine midpoint grid, and the
set-valued cases worked out by hand from 4*A*f <= v.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import dblquad

from orchestrator.config import parse_campaign
from orchestrator.config.space_coverage import Axis, speed_limit_removed_fraction
from orchestrator.errors import UserInputError
from tests.testing.campaign import campaign_yaml, line_of


def _quadrature(f0: float, f1: float, a0: float, a1: float, v: float) -> float:
    """1 - (area where 4 A f <= v) / (box area), by numerical integration over A then f."""
    area, _ = dblquad(
        lambda _f, _a: 1.0,
        a0,
        a1,
        lambda a: f0,
        lambda a: min(f1, max(f0, v / (4.0 * a))) if a > 0 else f1,
        epsabs=1e-12,
        epsrel=1e-10,
    )
    return 1.0 - area / ((f1 - f0) * (a1 - a0))


def _grid_count(f0: float, f1: float, a0: float, a1: float, v: float, n: int = 2000) -> float:
    f = f0 + (np.arange(n) + 0.5) * (f1 - f0) / n
    a = a0 + (np.arange(n) + 0.5) * (a1 - a0) / n
    return float(np.mean(4.0 * a[:, None] * f[None, :] > v))


@pytest.mark.parametrize(
    ("f0", "f1", "a0", "a1", "v"),
    [
        (1.0, 7.0, 5.0, 30.0, 300.0),  # the curve crosses the top and the right edge
        (0.32, 4.8, 10.0, 30.0, 300.0),  # the dry run's range at a 300 deg/s limit
        (0.5, 6.0, 0.0, 30.0, 200.0),  # amplitude from zero
        (1.0, 2.0, 10.0, 20.0, 60.0),  # the curve cuts the bottom and the top edges
        (1.0, 7.0, 5.0, 30.0, 720.0),  # the paper's limit: only the fast corner goes
        (1.0, 2.0, 1.0, 2.0, 100.0),  # the limit above the whole box: nothing goes
    ],
)
def test_box_fraction_matches_quadrature_and_a_grid_count(
    f0: float, f1: float, a0: float, a1: float, v: float
) -> None:
    got = speed_limit_removed_fraction(Axis(f0, f1), Axis(a0, a1), v)
    assert got == pytest.approx(_quadrature(f0, f1, a0, a1, v), abs=1e-8)
    assert got == pytest.approx(_grid_count(f0, f1, a0, a1, v), abs=2e-3)


def test_set_valued_axes_weigh_each_value_equally() -> None:
    # Frequency 0.32..4.8 Hz, amplitudes 10, 20, 30 deg, v = 300: A f <= 75, so 10 deg keeps
    # all (f <= 7.5), 20 deg loses f > 3.75 and 30 deg loses f > 2.5, of a 4.48 Hz range.
    expected = (0.0 + (4.8 - 3.75) / 4.48 + (4.8 - 2.5) / 4.48) / 3
    got = speed_limit_removed_fraction(Axis(0.32, 4.8), Axis(10, 30, (10.0, 20.0, 30.0)), 300)
    assert got == pytest.approx(expected, rel=1e-12)
    # Frequencies 1, 2, 3 Hz over 10..30 deg, v = 240: A <= 60 / f: 60, 30, 20 deg.
    got = speed_limit_removed_fraction(Axis(1, 3, (1.0, 2.0, 3.0)), Axis(10, 30), 240)
    assert got == pytest.approx((0.0 + 0.0 + 10 / 20) / 3, rel=1e-12)
    # Both sets, v = 240 (A f <= 60): of the nine settings only 3 Hz x 30 deg (90) is over;
    # 2 x 30 and 3 x 20 sit exactly on the limit, which the rig allows.
    got = speed_limit_removed_fraction(
        Axis(1, 3, (1.0, 2.0, 3.0)), Axis(10, 30, (10.0, 20.0, 30.0)), 240
    )
    assert got == pytest.approx(1 / 9)


def _campaign(speed_deg_s: float) -> str:
    return campaign_yaml(
        bare=True,
        name="cover",
        rig={"port": "sim://dragonskin?seed=1", "limits": {"max_speed_deg_s": speed_deg_s}},
        search_space={"frequency": {"min": 1, "max": 2}, "amplitude_deg": {"min": 10, "max": 20}},
    )


def test_the_campaign_reports_the_share_and_refuses_a_limit_that_leaves_nothing() -> None:
    cfg = parse_campaign(_campaign(60), "c.yaml")
    assert cfg.speed_limit_removes() == pytest.approx(_quadrature(1, 2, 10, 20, 60), abs=1e-8)
    # 4 * 10 deg * 1 Hz = 40 deg/s: only the slowest corner is playable, an area of zero.
    text = _campaign(40)
    line = line_of(text, "max_speed_deg_s")
    with pytest.raises(
        UserInputError, match=rf"c\.yaml:{line}: rig\.limits\.max_speed_deg_s: 40 deg/s"
    ):
        parse_campaign(text, "c.yaml")
