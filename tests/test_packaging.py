"""The package builds from pyproject.toml without a deprecation warning (issue 25).

setuptools warns that ``project.license`` as a TOML table stops building by 2027-02-18; the
SPDX string it wants is read from setuptools 77 on (PEP 639). The metadata is built here by
the real build backend, with every warning an error, in a subprocess (as pip runs it).
"""

from __future__ import annotations

import email.parser
import subprocess
import sys
import tomllib
from pathlib import Path

import setuptools
from packaging.requirements import Requirement
from packaging.version import Version

ROOT = Path(__file__).resolve().parent.parent


def test_the_metadata_builds_with_warnings_as_errors_and_names_the_licence(tmp_path: Path) -> None:
    build = (
        "import sys, setuptools.build_meta as b; "
        "print(b.prepare_metadata_for_build_wheel(sys.argv[1]))"
    )
    done = subprocess.run(
        [sys.executable, "-W", "error", "-c", build, str(tmp_path)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    dist_info = tmp_path / done.stdout.strip().splitlines()[-1]
    metadata = email.parser.Parser().parsestr((dist_info / "METADATA").read_text("utf-8"))
    assert metadata["License-Expression"] == "MIT"
    assert metadata["Name"] == "tentacle"


def test_the_installed_setuptools_meets_the_build_floor() -> None:
    # `pip install --no-build-isolation` and `make` build with the environment's setuptools.
    requires = tomllib.loads((ROOT / "pyproject.toml").read_text("utf-8"))["build-system"]
    (floor,) = [Requirement(r) for r in requires["requires"] if r.startswith("setuptools")]
    assert floor.specifier.contains(Version("77.0.0"))  # the first that reads an SPDX string
    assert not floor.specifier.contains(Version("76.1.0"))
    assert floor.specifier.contains(Version(setuptools.__version__))
