"""The firmware's build: ``make`` compiles it with avr-gcc, reports avr-size and refuses a
build that leaves the stack less than a quarter of the SRAM; the CRC table compiled into it
is the polynomial's.

Independent truths: avr-size's own section sizes, the ATmega328P's 2048 bytes of SRAM, and
the CRC-16/CCITT-FALSE definition computed bit by bit (tests/drivers/test_protocol.py's reference).
"""

from __future__ import annotations

import math
import re
import subprocess
from pathlib import Path

from tests.testing.cosim import require_simavr
from tests.testing.frames import crc_reference

FIRMWARE = Path(__file__).resolve().parents[2] / "firmware"


def test_the_build_reports_its_size_and_keeps_a_quarter_of_sram(tmp_path: Path) -> None:
    require_simavr()
    out = subprocess.run(
        ["make", "-C", str(FIRMWARE), f"BUILD={tmp_path}"], capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "tentacle-rig.elf").is_file() and (tmp_path / "tentacle-rig.hex").is_file()
    sizes = subprocess.run(
        ["avr-size", "-A", str(tmp_path / "tentacle-rig.elf")], capture_output=True, text=True
    ).stdout
    ram = sum(int(m[2]) for m in re.finditer(r"^\.(data|bss|noinit)\s+(\d+)", sizes, re.M))
    assert f"static RAM {ram} of 2048 bytes" in out.stdout
    assert ram <= 2048 * 3 // 4


def test_a_build_short_of_stack_fails(tmp_path: Path) -> None:
    require_simavr()
    out = subprocess.run(
        ["make", "-C", str(FIRMWARE), f"BUILD={tmp_path}", "SRAM_BYTES=1024"],
        capture_output=True,
        text=True,
    )
    assert out.returncode != 0
    assert "error: static RAM" in out.stderr
    assert not (tmp_path / "tentacle-rig.elf").exists()  # no ELF left to flash by mistake


def test_the_crc_table_is_the_polynomials() -> None:
    text = (FIRMWARE / "src" / "crc_table.h").read_text()
    body = text[text.index("= {") :]
    table = [int(v, 16) for v in re.findall(r"0x([0-9A-F]{4})", body)]
    assert len(table) == 256
    # table[i] is the register after the byte i alone from 0; so CRC(b) from 0xFFFF steps
    # by the table exactly as the bitwise definition does.
    for i in range(256):
        crc = 0
        crc ^= i << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
        assert table[i] == crc
    data = b"123456789"
    crc = 0xFFFF
    for b in data:
        crc = ((crc << 8) & 0xFFFF) ^ table[(crc >> 8) ^ b]
    assert crc == crc_reference(data) == 0x29B1


def test_the_sine_table_is_the_quarter_sine() -> None:
    # firmware/src/sine_table.h: table[i] = round(16384 * sin(i / 256 * pi / 2)), i = 0..256
    text = (FIRMWARE / "src" / "sine_table.h").read_text()
    body = text[text.index("= {") :]
    table = [int(v) for v in re.findall(r"-?\d+", body)]
    assert table == [round(16384 * math.sin(i / 256 * math.pi / 2)) for i in range(257)]
