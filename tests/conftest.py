"""Test-suite configuration.

In CI (``CI`` set, as `.ci/run` runs) hypothesis draws its examples from a fixed seed, so a
run is reproducible and a red build can be replayed; locally it explores afresh each run.
"""

from __future__ import annotations

import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True, database=None, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")
