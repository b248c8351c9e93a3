"""estimators.shape is split by job (issue 26), and its numba kernel still caches on disk.

The project's limits (no source file over 500 lines, no function over 80 outside numba
kernels) are checked on the package's own files, read with ``ast``; the cache is checked in
a real subprocess, by numba's own compile statistics.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import estimators
from estimators.shape import affine_centerline

SHAPE = Path(estimators.__file__).parent / "shape"
# Allowed past 80 lines: the numba kernel and its builder (a kernel calling helpers defined
# outside it would miss numba's disk cache, so the kernel is written as one body).
KERNEL_BUILDERS = {"_build_kernel", "kernel"}


def _shape_sources() -> list[Path]:
    # Before the split estimators/shape.py was one module: then that file is the package.
    return sorted(SHAPE.glob("*.py")) if SHAPE.is_dir() else [SHAPE.with_suffix(".py")]


def test_each_shape_module_is_short_and_says_what_it_owns() -> None:
    sources = _shape_sources()
    assert len(sources) > 1, "estimators.shape should be a package, one module a job"
    for path in sources:
        text = path.read_text("utf-8")
        assert len(text.splitlines()) <= 500, f"{path.name} is over 500 lines"
        tree = ast.parse(text)
        assert ast.get_docstring(tree), f"{path.name} has no module docstring"
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef) and node.name not in KERNEL_BUILDERS:
                length = (node.end_lineno or node.lineno) - node.lineno + 1
                assert length <= 80, f"{path.name}: {node.name} is {length} lines"


_RUN_KERNEL = """
import json
from estimators import shape
from estimators.shape import kernel
shape.affine_centerline([1.0, 2.0], [0.0, 0.5, 1.0], 0.2)
stats = kernel._KERNEL.stats
print(json.dumps({"hits": sum(stats.cache_hits.values()),
                  "misses": sum(stats.cache_misses.values())}))
"""


def test_a_fresh_process_loads_the_kernel_from_numbas_disk_cache() -> None:
    # This process compiles the kernel (once, after it moved or changed: the cache is keyed
    # by its file) or loads it; a fresh process must then load it, not compile again.
    affine_centerline([1.0, 2.0], [0.0, 0.5, 1.0], 0.2)
    done = subprocess.run(
        [sys.executable, "-c", _RUN_KERNEL], capture_output=True, text=True, timeout=240
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert json.loads(done.stdout.strip().splitlines()[-1]) == {"hits": 1, "misses": 0}
