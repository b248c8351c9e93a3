"""Shared by the tests that run the compiled firmware under libsimavr (``simavr://``).

``require_simavr()`` builds the firmware and the harness with make (a no-op when they are up
to date). A machine without the toolchain skips those tests, except in CI (``CI`` set),
where the tests fail: a skipped test of a real component would pass silently there.
"""

from __future__ import annotations

import os

import pytest

from drivers.sim.cosim import ensure_built, missing_tools


def require_simavr() -> None:
    missing = missing_tools()
    if missing:
        message = (
            f"the firmware toolchain is missing ({', '.join(missing)}): "
            "run `make system-deps` (system-packages.txt)"
        )
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)
    ensure_built()
