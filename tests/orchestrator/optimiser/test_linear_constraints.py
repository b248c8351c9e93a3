"""The linear constraints' text: what it means, and where bad text is wrong.

Truth: the coefficients and bound written out by hand for each text (a ``>=`` is the ``<=``
of the negated sides), and the column of the first character the reader cannot take,
counted by hand from the text.
"""

from __future__ import annotations

import pytest

from orchestrator.optimiser.linear_constraints import ConstraintSyntaxError, parse
from orchestrator.optimiser.wave_space import VARIABLES


@pytest.mark.parametrize(
    ("text", "coefficients", "bound"),
    [
        ("amplitude_deg + 2*offset_deg <= 40", {"amplitude_deg": 1.0, "offset_deg": 2.0}, 40.0),
        (
            "-frequency_hz + 0.5 amplitude_deg >= -3",
            {"frequency_hz": 1.0, "amplitude_deg": -0.5},
            3.0,
        ),
        ("offset_deg - 1.5e1 * rise_fraction<=0", {"offset_deg": 1.0, "rise_fraction": -15.0}, 0.0),
        (
            "amplitude_deg + amplitude_deg - offset_deg <= +7",
            {"amplitude_deg": 2.0, "offset_deg": -1.0},
            7.0,
        ),
    ],
)
def test_a_constraint_reads_as_its_coefficients_and_bound(
    text: str, coefficients: dict[str, float], bound: float
) -> None:
    c = parse(text, VARIABLES)
    assert dict(c.coefficients) == coefficients
    assert c.bound == bound
    assert c.text == text


@pytest.mark.parametrize(
    ("text", "column", "words"),
    [
        ("amplitude_deg + 2*offset <= 40", 19, "unknown parameter 'offset'"),
        ("amplitude_deg + 2*offset_deg < 40", 30, "unexpected '<'"),
        ("amplitude_deg 2*offset_deg <= 40", 15, "expected '+', '-'"),
        ("amplitude_deg + <= 40", 17, "expected a parameter name"),
        ("amplitude_deg <= ", 17, "expected a number"),
        ("amplitude_deg <= 40 + offset_deg", 21, "unexpected '+' after the bound"),
        ("amplitude_deg + 2*offset_deg", 29, "expected '<=' or '>='"),
        ("__import__('os') <= 1", 11, "unexpected '('"),
        ("amplitude_deg - amplitude_deg <= 1", 1, "the coefficients cancel"),
    ],
)
def test_bad_text_is_refused_at_its_column(text: str, column: int, words: str) -> None:
    with pytest.raises(ConstraintSyntaxError) as err:
        parse(text, VARIABLES)
    assert err.value.column == column
    assert words in str(err.value)
    assert f"column {column}" in str(err.value)
