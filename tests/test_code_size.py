"""Files a newcomer can read: no module over 500 lines, no function over 80, in the code and
in the tests and benchmarks. The exceptions are the numba kernels (one compiled function
each: split, they would cross the compiled boundary in the hot loop) and the migrations
(each a frozen record of one schema change)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TREES = ("orchestrator", "drivers", "estimators", "tests", "benchmarks")
MAX_FILE_LINES = 500
MAX_FUNCTION_LINES = 80
NUMBA_KERNELS = {
    ("drivers/sim/physics.py", "_rhs"),
    ("estimators/shape/kernel.py", "_build_kernel"),
    ("estimators/shape/kernel.py", "kernel"),
}


def _modules() -> list[Path]:
    return [
        p
        for tree in TREES
        for p in sorted((ROOT / tree).rglob("*.py"))
        if "migrations" not in p.relative_to(ROOT).parts
    ]


def test_no_module_is_over_500_lines() -> None:
    long = {
        str(p.relative_to(ROOT)): n
        for p in _modules()
        if (n := p.read_text(encoding="utf-8").count("\n")) > MAX_FILE_LINES
    }
    assert long == {}


def test_no_function_is_over_80_lines_outside_the_numba_kernels() -> None:
    long = {}
    for p in _modules():
        name = str(p.relative_to(ROOT))
        for node in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                lines = (node.end_lineno or node.lineno) - node.lineno + 1
                if lines > MAX_FUNCTION_LINES and (name, node.name) not in NUMBA_KERNELS:
                    long[f"{name}:{node.lineno} {node.name}"] = lines
    assert long == {}


def test_the_exceptions_are_still_numba_kernels() -> None:
    """An exception that stopped being a compiled kernel (or went) leaves the list."""
    for name, function in NUMBA_KERNELS:
        text = (ROOT / name).read_text(encoding="utf-8")
        assert f"def {function}(" in text and "numba" in text, (name, function)
