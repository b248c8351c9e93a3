"""Each make target installs only the Debian packages it needs (issue 25).

`make firmware` used to install every system package, Chromium and PostgreSQL too. The
truth here is what make itself would run: ``make -n TARGET`` prints the install step with
its package list expanded, without running anything but the dry run.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
# What the firmware's build and its libsimavr harness need (docs/firmware.md).
FIRMWARE = {"gcc-avr", "avr-libc", "simavr", "libsimavr-dev", "libelf-dev"}


def would_install(target: str) -> set[str]:
    """The packages ``make TARGET`` checks for and installs when missing."""
    done = subprocess.run(
        ["make", "--no-print-directory", "-n", target],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    lists = re.findall(r"for p in ([^;]*); do dpkg -s", done.stdout)
    assert lists, f"make -n {target} shows no install step:\n{done.stdout}"
    return {name for names in lists for name in names.split()}


def listed_packages() -> set[str]:
    lines = (ROOT / "system-packages.txt").read_text(encoding="utf-8").splitlines()
    return {line.strip() for line in lines if line.strip() and line[0] not in "#["}


@pytest.mark.parametrize("target", ["firmware", "harness"])
def test_the_firmware_targets_install_only_the_avr_toolchain(target: str) -> None:
    got = would_install(target)
    assert got == FIRMWARE
    assert not {"chromium", "chromium-driver", "postgresql"} & got


def test_flash_adds_avrdude_and_test_installs_everything_listed() -> None:
    assert would_install("flash") == FIRMWARE | {"avrdude"}
    everything = listed_packages()
    assert {"chromium", "chromium-driver", "postgresql", "e2fsprogs", "avrdude"} <= everything
    assert would_install("test") == everything
