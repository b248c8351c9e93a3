"""``tentacle sim serve``: the compiled firmware under simavr served on a pty by path and as
``usb:SERIAL`` (issue 29, the rehearsal docs/quickstart-real-rig.md describes).

The served board is checked through the driver a lab uses (drivers.rig.SerialRig) in this
process, over the real pty: each wave's recording holds the samples its duration and rate
give, with nothing dropped (the co-simulation paces device time to the wall clock, which
libsimavr's pty does not); the port survives the driver's close and reopen
(``SerialRig.reconnect``, drivers.rig_port.reopen) and a new SerialRig on the link; a mass
hung with ``hang GRAMS`` moves the tared load by the twin's own counts per newton times its
weight (scipy's standard gravity); SIGTERM ends it with exit status 0 within seconds and
its links gone. Bad input is refused with exit status 2, naming the problem, and leaves
nothing behind.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

import pytest
from scipy.constants import g

from drivers.rig import SerialRig
from drivers.sim.protocol_simavr import wave_of_blob
from drivers.sim.twin import Twin
from drivers.waveform import Waveform
from tests.testing.cli import run
from tests.testing.cosim import require_simavr
from tests.testing.quickstart import ServedBoard

TRUTH_WAIT_S = 30.0  # wall time: the co-simulation may be starved on a loaded machine

SERIAL = "A10K7QX2"
RATE = 1000


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["sim://dragonskin", "--link", "{tmp}/tty"], "only the compiled firmware"),
        (["simavr://dragonskin"], "give --link PATH, --serial SERIAL"),
        (["simavr://dragonskin", "--link", "{tmp}/no/tty"], "does not exist"),
        (["simavr://dragonskin", "--link", "{tmp}/file"], "exists and is not a symlink"),
        (["simavr://dragonskin", "--serial", "A1", "--by-id", "{tmp}/no"], "--by-id: folder"),
        (["simavr://dragonskin", "--serial", "a/b", "--by-id", "{tmp}"], "--serial:"),
        (["simavr://dragonskin", "--by-id", "{tmp}", "--link", "{tmp}/tty"], "only with --serial"),
        (["simavr://dragonskin", "--link", "{tmp}/t", "--truth-dir", "{tmp}/no"], "--truth-dir"),
    ],
)
def test_bad_input_is_refused_and_nothing_is_made(
    args: list[str], says: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "file").write_text("a regular file")
    code, _, err = run(capsys, "sim", "serve", *(a.format(tmp=tmp_path) for a in args))
    assert code == 2 and says in err and "Traceback" not in err, err
    assert sorted(os.listdir(tmp_path)) == ["file"]


def _rest(rig: SerialRig, seconds: float, index: int) -> None:
    wave = Waveform(1.0 / seconds, 0.0, 0.0, warmup_cycles=0, measured_cycles=1)
    rec = rig.run(wave, trial_index=index)
    assert rec.quality.valid and rec.t_s.size == round(seconds * RATE), rec.quality
    assert rec.quality.frames_dropped == 0 and rec.quality.crc_errors == 0


def test_the_served_board_survives_reopening_and_ends_on_sigterm(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    require_simavr()
    (tmp_path / "by-id").mkdir()
    (tmp_path / "truth").mkdir()
    monkeypatch.setenv("TENTACLE_SERIAL_BY_ID", str(tmp_path / "by-id"))
    args = ["sim", "serve", "simavr://dragonskin?seed=1", "--link", "tty-rig"]
    args += ["--serial", SERIAL, "--by-id", "by-id", "--truth-dir", "truth"]
    board = ServedBoard(args, tmp_path)
    try:
        assert board.served["port"] == f"usb:{SERIAL}"
        with SerialRig(f"usb:{SERIAL}", length_m=0.22) as rig:
            empty = rig.tare(trial_index=0).load_offset_counts
            _rest(rig, 1.0, 0)
            rig.reconnect()  # the driver's close and reopen of the same port
            _rest(rig, 1.5, 1)
            assert board.request("hang 200").startswith("HUNG ")
            loaded = rig.tare(trial_index=2).load_offset_counts
            assert board.request("hang 0") == "HUNG 0"
        with SerialRig(str(tmp_path / "tty-rig"), length_m=0.22) as rig:  # another opener
            rig.tare(trial_index=3)
            _rest(rig, 1.0, 4)
        cpn = Twin.from_preset("dragonskin", seed=1).calibration.load.counts_per_newton
        assert (loaded - empty) / (0.2 * g) == pytest.approx(cpn, rel=0.025)
        # the board writes a wave's truth after the wave's end reached the host: wait
        truths = _files_when(tmp_path / "truth", 3)
        periods = [1 / wave_of_blob(t.read_bytes()).frequency_hz for t in truths]
        assert [round(p, 3) for p in periods] == [1.0, 1.5, 1.0]
        assert math.isclose(periods[1], 1.5, rel_tol=1e-4)
    finally:
        code, seconds = board.stop()
    assert code == 0 and seconds < 10
    assert not (tmp_path / "tty-rig").exists() and not os.listdir(tmp_path / "by-id")


def _files_when(folder: Path, count: int) -> list[Path]:
    """The ``*.npz`` files in ``folder`` once there are ``count`` of them (bounded wait)."""
    deadline = time.monotonic() + TRUTH_WAIT_S
    while len(found := sorted(folder.glob("*.npz"))) < count and time.monotonic() < deadline:
        time.sleep(0.1)
    return found
