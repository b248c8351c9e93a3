"""Package boundaries and torch-free command paths, checked on the real import graph."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("torch", "botorch", "gpytorch", "cv2", "matplotlib")


def _imported_top_packages(package: str, *, outside: str | None = None) -> set[str]:
    """Every top-level package named in an import statement anywhere under ``package``
    (a module-level or a lazy one), leaving out the subpackage ``outside`` if given."""
    names: set[str] = set()
    for path in (ROOT / package).rglob("*.py"):
        if outside is not None and path.is_relative_to(ROOT / package / outside):
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                names.update(alias.name.split(".")[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return names


def test_drivers_never_import_orchestrator() -> None:
    assert "orchestrator" not in _imported_top_packages("drivers")


def test_estimators_import_neither_orchestrator_nor_drivers() -> None:
    imported = _imported_top_packages("estimators")
    assert "orchestrator" not in imported
    assert "drivers" not in imported


def test_only_drivers_sim_imports_estimators() -> None:
    # The simulator scores its own ground truth with the estimators' shape fits and metrics;
    # the driver of a real rig (rig, protocol, recording, calibration, ...) needs none of it.
    assert "estimators" not in _imported_top_packages("drivers", outside="sim")


def _heavy_modules_after(argv: list[str], cwd: Path) -> tuple[int, list[str]]:
    """Run the CLI in a fresh interpreter; the heavy packages loaded by the time it exits."""
    code = (
        "import sys, atexit\n"
        f"atexit.register(lambda: print('HEAVY=' + ','.join(m for m in {HEAVY!r} "
        "if m in sys.modules)))\n"
        "from orchestrator.cli import main\n"
        f"main({argv!r})\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=120,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"},
    )
    line = next(ln for ln in proc.stdout.splitlines() if ln.startswith("HEAVY="))
    return proc.returncode, [m for m in line.removeprefix("HEAVY=").split(",") if m]


@pytest.mark.parametrize(
    "argv",
    [
        ["check", str(ROOT / "campaigns" / "dry-run.yaml"), "--json"],
        ["results", "list", "--db", "results.db", "--json"],
        ["twin", "--help"],
    ],
    ids=["check", "results-list", "twin-help"],
)
def test_light_commands_do_not_import_torch(argv: list[str], tmp_path: Path) -> None:
    rc, heavy = _heavy_modules_after(argv, tmp_path)
    # results list on a missing database is a user error (2); the others succeed.
    assert rc in (0, 2)
    assert heavy == []
