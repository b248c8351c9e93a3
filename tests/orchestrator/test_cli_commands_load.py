"""A missing or broken command module stops the CLI at start-up (it is a broken install)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _start_cli_with(setup: str) -> subprocess.CompletedProcess[str]:
    """Import the CLI in a fresh interpreter after ``setup`` ran."""
    code = f"{setup}\nimport orchestrator.cli\nprint('CLI LOADED')\n"
    return subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=120,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"},
    )


@pytest.mark.parametrize("name", ["label", "demo"])
def test_missing_command_module_is_an_import_error(name: str) -> None:
    # None in sys.modules is how Python spells "this module cannot be imported".
    proc = _start_cli_with(f"import sys; sys.modules['orchestrator.commands.{name}'] = None")
    assert proc.returncode != 0
    assert "CLI LOADED" not in proc.stdout
    assert "ModuleNotFoundError" in proc.stderr
    assert f"orchestrator.commands.{name}" in proc.stderr


_BROKEN_SERVE = """
import importlib.abc, importlib.util, sys

class Broken(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    def find_spec(self, name, path=None, target=None):
        if name == "orchestrator.commands.serve":
            return importlib.util.spec_from_loader(name, self)
        return None

    def create_module(self, spec):
        return None

    def exec_module(self, module):
        raise ImportError("cannot import name 'gone' from 'somewhere'")

sys.meta_path.insert(0, Broken())
"""


def test_broken_command_module_is_an_import_error() -> None:
    # The module is there but its own import fails, as with a half-installed dependency.
    proc = _start_cli_with(_BROKEN_SERVE)
    assert proc.returncode != 0
    assert "CLI LOADED" not in proc.stdout
    assert "ImportError: cannot import name 'gone'" in proc.stderr


def test_every_command_module_loads() -> None:
    proc = _start_cli_with("")
    assert proc.returncode == 0, proc.stderr
    assert "CLI LOADED" in proc.stdout
