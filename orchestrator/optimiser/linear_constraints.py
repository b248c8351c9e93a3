"""Linear constraints between the wave's parameters, read from text without ``eval``.

A constraint is a sum of terms, a comparison and a number: ``amplitude_deg + 2*offset_deg
<= 40``, ``-frequency_hz + 0.1 * amplitude_deg >= 0``. A term is ``[sign] [number [*]]
name``; the names are the search space's (:data:`orchestrator.optimiser.wave_space.VARIABLES`);
a name may appear more than once (its coefficients add up). Bad text is refused with a
:class:`ConstraintSyntaxError` naming the 1-based column where reading stopped.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

_TOKEN = re.compile(
    r"\s*(?:(?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)|(?P<name>[A-Za-z_][A-Za-z0-9_]*)"
    r"|(?P<op><=|>=|[+\-*]))"
)


class ConstraintSyntaxError(ValueError):
    """A constraint's text is not a linear inequality over the space's names."""

    def __init__(self, text: str, column: int, why: str) -> None:
        super().__init__(f"{why} at column {column} of {text!r}")
        self.text = text
        self.column = column


@dataclass(frozen=True)
class LinearConstraint:
    """``sum(coefficients[name] * name) <= bound`` (a ``>=`` is stored negated)."""

    coefficients: tuple[tuple[str, float], ...]
    bound: float
    text: str

    def value(self, columns: dict[str, NDArray[np.float64]]) -> NDArray[np.float64]:
        """``sum(c * x) - bound`` at each point (``<= 0`` satisfies it)."""
        total: NDArray[np.float64] | float = -self.bound
        for name, c in self.coefficients:
            total = total + c * columns[name]
        return np.asarray(total, dtype=np.float64)

    def satisfied(self, columns: dict[str, NDArray[np.float64]], tol: float) -> NDArray[np.bool_]:
        return np.asarray(self.value(columns) <= tol)


def _tokens(text: str) -> list[tuple[str, str, int]]:
    """(kind, text, 1-based column) of each token; anything else is a syntax error."""
    out: list[tuple[str, str, int]] = []
    pos = 0
    stripped = text.rstrip()
    while pos < len(stripped):
        m = _TOKEN.match(stripped, pos)
        if m is None or m.end() == pos:
            col = pos + 1 + (len(stripped[pos:]) - len(stripped[pos:].lstrip()))
            raise ConstraintSyntaxError(text, col, f"unexpected {stripped[col - 1]!r}")
        kind = m.lastgroup
        assert kind is not None
        out.append((kind, m.group(kind), m.start(kind) + 1))
        pos = m.end()
    return out


def parse(text: str, names: Iterable[str]) -> LinearConstraint:
    """One constraint from its text; ``names`` are the variables it may use."""
    if not isinstance(text, str):
        raise ConstraintSyntaxError(str(text), 1, "expected text like 'amplitude_deg <= 30'")
    allowed = tuple(names)
    toks = _tokens(text)
    end = len(text.rstrip()) + 1
    coeffs: dict[str, float] = {}
    i = 0
    expect_term = True
    while i < len(toks) and toks[i][1] not in ("<=", ">="):
        sign = 1.0
        if not expect_term:
            _, tok, col = toks[i]
            if tok not in ("+", "-"):
                raise ConstraintSyntaxError(
                    text, col, f"expected '+', '-', '<=' or '>=', got {tok!r}"
                )
            sign = -1.0 if tok == "-" else 1.0
            i += 1
        if i < len(toks) and toks[i][1] in ("+", "-"):  # a leading or unary sign: '+ -2*x'
            sign *= -1.0 if toks[i][1] == "-" else 1.0
            i += 1
        i, name, coef = _term(text, toks, i, end, allowed)
        coeffs[name] = coeffs.get(name, 0.0) + sign * coef
        expect_term = False
    if expect_term:
        col = toks[i][2] if i < len(toks) else end
        raise ConstraintSyntaxError(text, col, "expected a term like '2*offset_deg'")
    if i >= len(toks):
        raise ConstraintSyntaxError(text, end, "expected '<=' or '>=' and a number")
    sense = toks[i][1]
    i += 1
    bound, i = _number(text, toks, i, end)
    if i < len(toks):
        raise ConstraintSyntaxError(text, toks[i][2], f"unexpected {toks[i][1]!r} after the bound")
    kept = tuple((n, c) for n, c in coeffs.items() if c != 0.0)
    if not kept:
        raise ConstraintSyntaxError(text, 1, "the coefficients cancel: no parameter is left")
    if sense == ">=":
        return LinearConstraint(tuple((n, -c) for n, c in kept), -bound, text)
    return LinearConstraint(kept, bound, text)


def _number(text: str, toks: Sequence[tuple[str, str, int]], i: int, end: int) -> tuple[float, int]:
    sign = 1.0
    if i < len(toks) and toks[i][1] in ("+", "-"):
        sign = -1.0 if toks[i][1] == "-" else 1.0
        i += 1
    if i >= len(toks) or toks[i][0] != "num":
        col = toks[i][2] if i < len(toks) else end
        raise ConstraintSyntaxError(text, col, "expected a number")
    value = sign * float(toks[i][1])
    if not math.isfinite(value):
        raise ConstraintSyntaxError(text, toks[i][2], "the number must be finite")
    return value, i + 1


def _term(
    text: str, toks: Sequence[tuple[str, str, int]], i: int, end: int, allowed: Sequence[str]
) -> tuple[int, str, float]:
    """``[number [*]] name`` from token ``i``: (next index, name, coefficient)."""
    coef = 1.0
    if i < len(toks) and toks[i][0] == "num":
        coef, i = float(toks[i][1]), i + 1
        if i < len(toks) and toks[i][1] == "*":
            i += 1
    if i >= len(toks) or toks[i][0] != "name":
        col = toks[i][2] if i < len(toks) else end
        what = "a parameter name" if coef == 1.0 else "a parameter name after the number"
        raise ConstraintSyntaxError(text, col, f"expected {what} ({', '.join(allowed)})")
    name, col = toks[i][1], toks[i][2]
    if name not in allowed:
        raise ConstraintSyntaxError(
            text, col, f"unknown parameter {name!r} (the space has {', '.join(allowed)})"
        )
    if not math.isfinite(coef):
        raise ConstraintSyntaxError(text, col, "the coefficient must be finite")
    return i + 1, name, coef


def parse_all(texts: Sequence[str], names: Iterable[str]) -> tuple[LinearConstraint, ...]:
    """Every constraint; the first bad one raises (its index is the caller's to name)."""
    allowed = tuple(names)
    return tuple(parse(t, allowed) for t in texts)


def as_matrix(
    constraints: Sequence[LinearConstraint], names: Sequence[str]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(A, b)`` with ``A @ x <= b`` for ``x`` ordered as ``names``."""
    a = np.zeros((len(constraints), len(names)))
    b = np.zeros(len(constraints))
    for k, c in enumerate(constraints):
        for name, coef in c.coefficients:
            a[k, names.index(name)] += coef
        b[k] = c.bound
    return a, b


def satisfied_all(
    a: NDArray[np.float64], b: NDArray[np.float64], x: ArrayLike, tol: float = 1e-9
) -> NDArray[np.bool_]:
    """Which rows of ``x`` (..., d) satisfy every ``A x <= b`` within ``tol`` (scaled)."""
    x = np.asarray(x, dtype=np.float64)
    if len(b) == 0:
        return np.ones(x.shape[:-1], dtype=np.bool_)
    lhs = x @ a.T
    scale = np.maximum(1.0, np.abs(b))
    return np.asarray(np.all(lhs <= b + tol * scale, axis=-1))
