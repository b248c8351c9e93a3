"""The tests' own layout: what tests share lives in ``tests/testing/``, and no test module
imports another as a library; the CLI is started as a subprocess in one place.

The truth is the source itself, parsed with ``ast``: every import statement under tests/
(module-level or lazy, and in Python held in a string for a subprocess to run).
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from itertools import pairwise
from pathlib import Path

TESTS = Path(__file__).resolve().parent
LAUNCHER = TESTS / "testing" / "cli.py"


def _trees(path: Path) -> Iterator[tuple[int, ast.AST]]:
    """(line offset, syntax tree): the module's own, then that of each string in it that
    is Python with an import (a script a test hands to ``python -c``)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    yield 0, tree
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            if "import" not in node.value:
                continue
            try:
                yield node.lineno - 1, ast.parse(node.value)
            except SyntaxError:
                continue


def _imported_modules(path: Path) -> Iterator[tuple[int, str]]:
    """(line, dotted name) for every module an import statement in ``path`` names, the
    names a ``from X import a, b`` takes included (each may be a module)."""
    for offset, tree in _trees(path):
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    yield offset + node.lineno, alias.name
            elif isinstance(node, ast.ImportFrom):
                base = "." * node.level + (node.module or "")
                yield offset + node.lineno, base
                for alias in node.names:
                    yield offset + node.lineno, f"{base}.{alias.name}"


def _python_files() -> list[Path]:
    return sorted(p for p in TESTS.rglob("*.py") if ".venv" not in p.parts)


def test_no_test_module_imports_another_test_module() -> None:
    offenders = [
        f"{path.relative_to(TESTS)}:{line}: imports {name}"
        for path in _python_files()
        for line, name in _imported_modules(path)
        if name.rsplit(".", 1)[-1].startswith("test_")
    ]
    assert offenders == [], "move what is shared into tests/testing/:\n" + "\n".join(offenders)


def _starts_the_cli(node: ast.AST) -> bool:
    """An argument list with ``"-m", "orchestrator"`` in it: ``python -m orchestrator``."""
    if not isinstance(node, ast.List | ast.Tuple):
        return False
    words = [e.value if isinstance(e, ast.Constant) else None for e in node.elts]
    return any(a == "-m" and b == "orchestrator" for a, b in pairwise(words))


def test_the_cli_is_started_as_a_subprocess_in_one_place() -> None:
    launchers = [
        f"{path.relative_to(TESTS)}:{node.lineno}"
        for path in _python_files()
        if path != LAUNCHER
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8")))
        if _starts_the_cli(node)
    ]
    assert launchers == [], "use tests.testing.cli (tentacle, run_tentacle):\n" + "\n".join(
        launchers
    )


def test_every_benchmark_module_imports() -> None:
    """A benchmark that imports a helper the tests moved away is broken without any test
    failing: each module of benchmarks/ is imported (not run) in a fresh interpreter."""
    import subprocess
    import sys

    names = sorted(
        f"benchmarks.{p.stem}"
        for p in (TESTS.parent / "benchmarks").glob("*.py")
        if p.stem not in ("__init__", "__main__")
    )
    code = "import importlib, sys\nfor n in sys.argv[1:]:\n    importlib.import_module(n)\n"
    proc = subprocess.run(
        [sys.executable, "-c", code, *names],
        cwd=TESTS.parent,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
