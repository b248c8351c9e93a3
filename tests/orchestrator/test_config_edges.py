"""Campaign files at their edges: YAML aliases (a bomb, a loop), what ``run`` refuses in a
rig's URL and rate, how units and names may be spelt, and files too deep or too big.

Line numbers are checked against where the text under test actually sits in the file we
wrote (found by searching the text), not against anything the loader computes.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from orchestrator.config import (
    config_hash,
    load_campaign,
)
from tests.testing.config_files import error_at, good_text, line_of, load_error, write

# ---------------------------------------------------------------------------- YAML aliases


def _alias_bomb(levels: int = 9, fan: int = 9) -> str:
    """The billion-laughs shape: level k lists level k-1 ``fan`` times (fan**levels leaves)."""
    lines = ["name: bomb", f"l0: &l0 [{', '.join(['lol'] * fan)}]"]
    for k in range(1, levels):
        lines.append(f"l{k}: &l{k} [{', '.join([f'*l{k - 1}'] * fan)}]")
    return "\n".join(lines) + "\n"


def test_an_alias_bomb_is_refused_at_the_line_it_explodes(tmp_path: Path) -> None:
    # 9 levels of 9 aliases stand for 9**9 = 387,420,489 strings; before the fix the loader
    # expanded them (27 s, then MemoryError). Counted by hand: level 0 is a list node and its
    # 9 strings (10 nodes), level k one list node and 9 copies of level k-1.
    sizes = [10]
    for _ in range(1, 9):
        sizes.append(1 + 9 * sizes[-1])
    first_over = next(k for k, s in enumerate(sizes) if s > 100_000)
    path = write(tmp_path, _alias_bomb())
    msg = load_error(path)
    assert msg.startswith(f"{path}:{line_of(path, f'l{first_over}: ')}: ")
    assert f"expands to {sizes[first_over]:,} nodes" in msg and "alias bomb" in msg


def test_a_recursive_alias_is_refused(tmp_path: Path) -> None:
    path = write(tmp_path, "name: loop\nx: &a [1, *a]\n")
    msg = load_error(path)  # before the fix: RecursionError
    assert msg.startswith(f"{path}:2: ") and "*a refers to a node that contains it" in msg


def test_modest_aliases_still_load(tmp_path: Path) -> None:
    text = good_text(tmp_path).replace(
        "amplitude_deg: {values: [10, 20, 30]}",
        "amplitude_deg: &amp {min: 5, max: 30}\n"
        "  abandoned:\n"
        "    - {frequency: {min: 5.5}, amplitude_deg: *amp, reason: stalls}\n",
    )
    cfg = load_campaign(write(tmp_path, text), check_files=False)
    assert cfg.search_space.abandoned[0].amplitude_deg.max == 30
    assert cfg.is_abandoned(5.6, 10.0) and not cfg.is_abandoned(5.4, 10.0)


# ---------------------------------------------------------------------------- what run refuses


@pytest.mark.parametrize(
    ("port", "words"),
    [
        ("sim://dragonskin?drop=2", "option drop='2': must be a fraction in [0, 1)"),
        ("sim://dragonskin?drop=-1", "option drop='-1': must be a fraction in [0, 1)"),
        ("sim://dragonskin?garbage=nan", "option garbage='nan': must be finite"),
        ("sim://dragonskin?seed=abc", "option seed='abc': must be a whole number >= 0"),
        ("sim://dragonskin?garbag=0.01", "garbag='0.01': unknown option; did you mean 'garbage'"),
        ("sim://dragonskn?seed=1", "no twin preset 'dragonskn'; did you mean 'dragonskin'"),
        ("sim://dragonskin?stall_after=-3", "option stall_after='-3': must be >= 0"),
        ("simavr://dragonskin?wiper=2", "option wiper='2': must be 0 or 1"),
        ("simavr://dragonskn?seed=1", "no twin preset 'dragonskn'; did you mean 'dragonskin'"),
    ],
)
def test_sim_port_options_are_checked_by_the_ports_own_parser(
    tmp_path: Path, port: str, words: str
) -> None:
    # Before the fix these passed `check` and crashed `run` when the port opened (simavr://
    # URLs until this session's fix too).
    text = good_text(tmp_path).replace("sim://dragonskin?seed=1", port)
    path = write(tmp_path, text)
    msg = load_error(path)
    scheme = port.split(":", 1)[0]
    assert msg.startswith(f"{path}:{line_of(path, 'port:')}: rig.port: {scheme} URL")
    assert words in msg


def test_every_sim_url_the_config_accepts_opens_the_simulated_port(tmp_path: Path) -> None:
    import serial

    import drivers.rig  # noqa: F401  (registers the sim:// handler with pyserial)

    port = "sim://ecoflex?seed=4&garbage=0.001&drop=0.002&stall_after=3&realtime=0"
    cfg = load_campaign(
        write(tmp_path, good_text(tmp_path).replace("sim://dragonskin?seed=1", port)),
        check_files=False,
    )
    link = serial.serial_for_url(cfg.rig.port)
    try:
        assert link.firmware.faults.drop == 0.002 and link.firmware.faults.seed == 4
    finally:
        link.close()


@pytest.mark.parametrize(
    ("rate", "words"),
    [
        ("0.4", "expected a whole number of samples per second (>= 1), got 0.4"),
        ("500.5", "expected a whole number of samples per second (>= 1), got 500.5"),
        ("5000", "5000 Hz is above the simulated rig's maximum of 2000 Hz"),
    ],
)
def test_sample_rate_must_be_a_rate_the_rig_streams(tmp_path: Path, rate: str, words: str) -> None:
    text = good_text(tmp_path).replace(
        '  port: "sim://dragonskin?seed=1"\n',
        f'  port: "sim://dragonskin?seed=1"\n  sample_rate_hz: {rate}\n',
    )
    msg = error_at(tmp_path, text, "sample_rate_hz")
    assert msg.startswith("rig.sample_rate_hz: ")
    assert words in msg


# ---------------------------------------------------------------------------- spellings


@pytest.mark.parametrize("spelt", ["Hz", "HZ", "hz", " Hz "])
def test_frequency_unit_is_read_case_insensitively(tmp_path: Path, spelt: str) -> None:
    text = good_text(tmp_path).replace(
        "{min: 0.5, max: 6.0}", f"{{min: 0.5, max: 6.0, unit: '{spelt}'}}"
    )
    cfg = load_campaign(write(tmp_path, text), check_files=False)
    assert cfg.search_space.frequency.unit == "hz"
    # The same campaign as one that leaves the unit at its default: the same hash.
    assert config_hash(cfg) == config_hash(
        load_campaign(write(tmp_path, good_text(tmp_path), "d.yaml"), check_files=False)
    )


@pytest.mark.parametrize("spelt", ["f/f0", "F/F0", "f / f0"])
def test_the_ratio_written_as_f_over_f0_gets_the_accepted_spelling(
    tmp_path: Path, spelt: str
) -> None:
    text = good_text(tmp_path).replace(
        "{min: 0.5, max: 6.0}", f"{{min: 0.5, max: 1.5, unit: '{spelt}'}}"
    )
    msg = error_at(tmp_path, text, "unit:")
    assert msg.startswith("search_space.frequency.unit: ")
    assert "did you mean 'ratio' (f/f0)?" in msg


def test_an_overlong_name_is_told_its_limit_and_why(tmp_path: Path) -> None:
    path = write(tmp_path, good_text(tmp_path).replace("name: t1", "name: " + "n" * 5000))
    msg = load_error(path)  # before the fix: "expected non-empty text"
    assert msg.startswith(f"{path}:1: name: expected at most 200 characters")
    assert "file names" in msg and "got 5000 characters" in msg
    assert "n" * 201 not in msg  # the 5000 characters are not echoed back


def test_absurdly_deep_nesting_is_refused_not_a_recursion_error(tmp_path: Path) -> None:
    path = write(tmp_path, "name: deep\nx: " + "[" * 3000 + "]" * 3000 + "\n")
    msg = load_error(path)  # before the fix: RecursionError from PyYAML's composer
    assert msg.startswith(f"{path}:2: ") and "nested more than 100 levels deep" in msg


def test_a_file_far_too_big_for_a_campaign_is_refused_unread(tmp_path: Path) -> None:
    path = tmp_path / "huge.yaml"
    path.write_text("# " + "x" * 1_500_000 + "\n")  # 1.5 MB of comment
    assert load_error(path) == (
        f"{path}: more than 1 MB; a campaign file is a few kilobytes of YAML"
    )
    if Path("/dev/zero").exists():  # endless: before the fix, read until MemoryError
        assert "more than 1 MB" in load_error(Path("/dev/zero"))
