"""End to end through ``sim://``: the real driver, framing and fault handling on the twin.

The independent truth is the twin itself: for the same seed, waveform and trial index,
``Twin.run_waveform`` gives the arrays the device had to send, so every sample the driver
hands back is compared with the twin's own sample at the same index. A fault may cost
samples; it must never change one.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
import serial

from drivers import protocol as p
from drivers.errors import EmergencyStopError, PortLostError, ServoStallError, StallError
from drivers.rig import RigSettings, SerialRig
from drivers.sim.firmware import SimFirmware
from drivers.sim.protocol_sim import parse_sim_url
from drivers.sim.twin import Twin, TwinRun
from drivers.waveform import Waveform
from tests.testing.sim_rig import (
    RATE,
    SEED,
    TRIAL,
    WAVE,
    assert_samples_are_the_twins,
    calibration,
    open_rig,
)


@pytest.fixture(scope="module")
def twin() -> Twin:
    return Twin.from_preset("dragonskin", seed=SEED)


@pytest.fixture(scope="module")
def reference(twin: Twin) -> TwinRun:
    return twin.run_waveform(WAVE, RATE, TRIAL)


def test_clean_run_is_the_twin_sample_for_sample(twin: Twin, reference: TwinRun) -> None:
    with open_rig(twin) as rig:
        rec = rig.run(WAVE, trial_index=TRIAL)
        fw = rig._port.firmware
        assert fw.state == p.DeviceState.PARKED  # parked after the wave
    q = rec.quality
    assert q.valid, q.reasons
    assert (q.frames_expected, q.frames_received, q.frames_dropped) == (1500, 1500, 0)
    assert (q.crc_errors, q.resyncs, q.stalls, q.reconnects) == (0, 0, 0, 0)
    k = assert_samples_are_the_twins(rec, reference, twin)
    np.testing.assert_array_equal(k, np.arange(1500))
    assert rec.truth is not None and rec.truth.twi == reference.truth.twi
    assert rec.source.startswith("sim://dragonskin")


def test_garbage_is_resynchronised_and_never_yields_a_wrong_sample(
    twin: Twin,
    reference: TwinRun,
) -> None:
    with open_rig(twin, "garbage=0.002") as rig:
        rec = rig.run(WAVE, trial_index=TRIAL)
    q = rec.quality
    # 1500 frames of 26 bytes at 0.2 %: about 78 corrupted frames; each one costs a sample.
    assert 30 < q.crc_errors < 140
    assert q.frames_dropped == q.frames_expected - q.frames_received > 0
    assert q.resyncs > 0
    assert_samples_are_the_twins(rec, reference, twin)


def test_dropped_frames_are_counted_and_judged(twin: Twin, reference: TwinRun) -> None:
    with open_rig(twin, "drop=0.01") as rig:
        light = rig.run(WAVE, trial_index=TRIAL)
    with open_rig(twin, "drop=0.2") as rig:
        heavy = rig.run(WAVE, trial_index=TRIAL)
    # Binomial(1500, 0.01): mean 15, sd 3.9; (0.2): mean 300, sd 15.5. Five sd either side.
    assert 0 < light.quality.frames_dropped <= 35
    assert light.quality.crc_errors == 0
    assert light.quality.valid  # within max_dropped_fraction = 10 %
    assert 222 <= heavy.quality.frames_dropped <= 378  # beyond it
    assert not heavy.quality.valid
    assert any("max_dropped_fraction" in r for r in heavy.quality.reasons)
    assert_samples_are_the_twins(light, reference, twin)
    assert_samples_are_the_twins(heavy, reference, twin)


def test_stall_is_flagged_and_its_lost_samples_counted(twin: Twin, reference: TwinRun) -> None:
    with open_rig(twin, "stall_after=0.5&stall_for=0.4", stall_timeout_s=0.2) as rig:
        rec = rig.run(WAVE, trial_index=TRIAL)
    q = rec.quality
    assert q.stalls == 1
    assert q.frames_dropped == 400  # the samples of the 0.4 s silence
    assert not q.valid and any("stall" in r for r in q.reasons)
    k = assert_samples_are_the_twins(rec, reference, twin)
    assert not np.any((k >= 500) & (k < 900))


def test_long_stall_raises_and_the_servo_is_parked(twin: Twin) -> None:
    rig = open_rig(
        twin,
        "stall_after=0.3&stall_for=1.5",
        stall_timeout_s=0.2,
        stall_abort_s=0.5,
        command_timeout_s=0.1,
    )
    fw = rig._port.firmware
    with rig, pytest.raises(StallError, match="no data") as stall:
        rig.run(WAVE, trial_index=TRIAL)
    assert fw.state == p.DeviceState.PARKED  # the PARK got through though the replies did not
    assert stall.value.samples_received == 300  # 0.3 s at 1 kHz: a stall with data


def test_disconnect_and_reconnect_mid_trial(twin: Twin, reference: TwinRun) -> None:
    with open_rig(twin, "disconnect_after=0.5&reconnect_after=0.3") as rig:
        cut = rig.run(WAVE, trial_index=TRIAL)
        fw = rig._port.firmware
        assert fw.boots == 2  # the board came back rebooted
        again = rig.run(WAVE, trial_index=TRIAL)
    assert cut.quality.reconnects == 1
    assert not cut.quality.valid
    assert any("vanished" in r for r in cut.quality.reasons)
    assert cut.quality.frames_received == 500
    assert_samples_are_the_twins(cut, reference, twin)
    assert again.quality.valid and again.quality.frames_received == 1500
    assert_samples_are_the_twins(again, reference, twin)


def test_disconnect_for_good_raises_port_lost(twin: Twin) -> None:
    rig = open_rig(twin, "disconnect_after=0.5", reconnect_budget_s=0.4)
    fw = rig._port.firmware
    with pytest.raises(PortLostError, match="did not come back"):
        rig.run(WAVE, trial_index=TRIAL)
    assert fw.disconnected and fw.wave is None  # no wave plays on a board without power
    rig.close()  # must not raise on a port that is gone


class _Stop(BaseException):
    """What the caller's abort check raises (the campaign's is TrialAborted)."""


@pytest.mark.parametrize("how", ["keyboard_interrupt", "abort_check"])
def test_interrupt_mid_wave_parks_the_servo(twin: Twin, how: str) -> None:
    # 0.4 s into a 3 s real-time wave the trial is interrupted, two ways:
    # - KeyboardInterrupt, raised where Ctrl-C lands mid-wave: the trial loop's wait for data.
    #   (A real SIGINT from a timer thread failed 2 of 3 full-suite runs on 2026-12-12, never
    #   alone, and not in 35 later tries: the run returned normally. The likely cause, a
    #   handler run inside a finaliser, where Python drops the exception, is real:
    #   tests/orchestrator/test_interrupts.py shows it. Hence the second way.)
    # - the caller's abort check (the campaign's InterruptGuard.check_abort), which the rig
    #   polls on every pass of that wait.
    # Either way the wave is cut short and the servo is at neutral.
    rig = open_rig(twin, "realtime=1")
    fw = rig._port.firmware
    wait = rig._cv.wait
    playing_since: list[float] = []
    exc: type[BaseException] = KeyboardInterrupt if how == "keyboard_interrupt" else _Stop

    def stop_once_played() -> None:
        if fw.state == p.DeviceState.WAVE:
            if not playing_since:
                playing_since.append(time.monotonic())
            if time.monotonic() - playing_since[0] > 0.4:
                raise exc

    def wait_then_interrupt(timeout: float | None = None) -> bool:
        stop_once_played()
        return wait(timeout)

    wave = Waveform(1.0, 0.1, warmup_cycles=0, measured_cycles=3)
    try:
        with pytest.raises(exc):
            if how == "keyboard_interrupt":
                rig._cv.wait = wait_then_interrupt  # type: ignore[method-assign]
                rig.run(wave, trial_index=1)
            else:
                rig.run(wave, trial_index=1, abort_check=stop_once_played)
        assert playing_since and time.monotonic() - playing_since[0] < 1.5  # cut short
        assert fw.state == p.DeviceState.PARKED
        assert fw.servo_counts == twin.calibration.servo.center_counts
    finally:
        rig._cv.wait = wait  # type: ignore[method-assign]
        rig.close()


def test_leaving_the_with_block_by_an_exception_parks(twin: Twin) -> None:
    short = Waveform(4.0, 0.1, warmup_cycles=0, measured_cycles=1)
    rig = open_rig(twin, park_after_run=False)
    fw = rig._port.firmware
    with pytest.raises(RuntimeError), rig:
        rig.run(short, trial_index=2)
        assert fw.state == p.DeviceState.IDLE  # holding the wave's last angle, not parked
        raise RuntimeError("the caller failed")
    assert fw.state == p.DeviceState.PARKED


def test_tare_zeroes_the_load_cell(twin: Twin) -> None:
    # The device averages 500 samples of the twin's rest signal (its own trial stream
    # 2**31 + tag, docs/protocol.md section 8); the host keeps that mean as the zero.
    rest = twin.run_waveform(Waveform(2.0, 0.0, warmup_cycles=0, measured_cycles=1), RATE, 2**31)
    with SerialRig(f"sim://dragonskin?seed={SEED}") as rig:
        tare = rig.tare(trial_index=0)
        rec = rig.run(Waveform(4.0, 0.0, warmup_cycles=0, measured_cycles=1), trial_index=0)
    expected = float(np.float32(rest.load_counts[:500].astype(np.float64).mean()))
    assert tare.load_offset_counts == expected
    assert rec.quality.valid, rec.quality.reasons  # tared: thrust has a zero
    np.testing.assert_allclose(
        rec.thrust_n, (rec.load_counts - expected) / rig.calibration.load.counts_per_newton
    )


@pytest.mark.parametrize(
    "url,word",
    [
        ("sim://dragonskin?drop=2", "drop"),
        ("sim://dragonskin?garbage=x", "garbage"),
        ("sim://dragonskin?bogus=1", "bogus"),
        ("sim://dragonskin?realtime=yes", "realtime"),
        ("sim://?seed=1", "preset"),
    ],
)
def test_bad_sim_urls_name_the_option(url: str, word: str) -> None:
    with pytest.raises(ValueError, match=word):
        parse_sim_url(url)


def test_sim_port_is_reachable_through_pyserial() -> None:
    import drivers.rig  # noqa: F401  (registers the handler package)

    port = serial.serial_for_url("sim://dragonskin?seed=1", do_not_open=True)
    assert type(port).__module__ == "drivers.sim.protocol_sim"


def test_real_time_gives_the_same_samples_and_heartbeats_outlast_the_watchdog(
    twin: Twin, reference: TwinRun
) -> None:
    # 1.5 s of wall time: longer than the device's 1 s watchdog, so the wave completes only
    # if the driver's heartbeats reach the device.
    with SerialRig(f"sim://dragonskin?seed={SEED}&realtime=1", calibration(twin)) as rig:
        rec = rig.run(WAVE, trial_index=TRIAL)
    assert rec.quality.valid, rec.quality.reasons
    assert rec.quality.frames_received == 1500
    assert_samples_are_the_twins(rec, reference, twin)


@pytest.mark.parametrize("bad", [-1, 1 << 31, 1.5, True])
def test_trial_index_out_of_range_is_refused(twin: Twin, bad: object) -> None:
    with open_rig(twin) as rig:
        with pytest.raises(ValueError, match="trial_index"):
            rig.run(WAVE, trial_index=bad)  # type: ignore[arg-type]
        assert rig._port.firmware.truths == {}  # nothing was played


class _Clock:
    """A wall clock for the device that can be set forward (its microsecond counter wraps)."""

    def __init__(self) -> None:
        self.offset = 0.0

    def __call__(self) -> float:
        return time.monotonic() + self.offset


def test_device_clock_wrapping_mid_trial_keeps_time_continuous(
    twin: Twin, reference: TwinRun
) -> None:
    clock = _Clock()
    port = serial.serial_for_url(f"sim://dragonskin?seed={SEED}", do_not_open=True)
    port.firmware = SimFirmware(twin, twin.calibration, clock=clock)
    port.open()
    with SerialRig(port, calibration(twin)) as rig:
        # 71.58 minutes of uptime: the uint32 microsecond counter wraps 0.3 s into the wave.
        clock.offset = (1 << 32) / 1e6 - 0.3 - (time.monotonic() - port.firmware._clock_ref)
        before = port.firmware.device_us(clock())
        rec = rig.run(WAVE, trial_index=TRIAL)
    assert (1 << 32) - 400_000 < before < (1 << 32) - 100_000  # the wave did cross the wrap
    assert rec.quality.valid, rec.quality.reasons
    np.testing.assert_allclose(rec.t_s, np.arange(1500) / RATE, atol=1e-9)
    assert_samples_are_the_twins(rec, reference, twin)


def test_another_sample_rate_is_set_on_the_device(twin: Twin) -> None:
    short = Waveform(2.0, 0.25, warmup_cycles=0, measured_cycles=1)
    ref = twin.run_waveform(short, 500.0, 8)
    with SerialRig(
        f"sim://dragonskin?seed={SEED}", calibration(twin), settings=RigSettings(sample_rate_hz=500)
    ) as rig:
        rec = rig.run(short, trial_index=8)
        assert rig.status().rate_hz == 500
    assert rec.sample_rate_hz == 500.0
    np.testing.assert_allclose(rec.t_s, np.arange(250) / 500.0, atol=1e-9)
    np.testing.assert_array_equal(rec.pressure_counts, ref.pressure_counts)


# ---------------------------------------------------------------------------- protocol v2


def test_an_estop_cuts_the_trial_and_refuses_the_next_until_released(twin: Twin) -> None:
    # The e-stop asserted 0.5 s into the stream (stream clock), held 2 wall seconds.
    with open_rig(twin, "estop_after=0.5&estop_for=2") as rig:
        with pytest.raises(EmergencyStopError) as cut:
            rig.run(WAVE, trial_index=TRIAL)
        rec = cut.value.recording
        assert rec is not None and rec.quality.frames_received == 501  # samples 0..500
        assert rec.sample_flags is not None and rec.sample_flags[-1] == p.SampleFlag.ESTOP
        assert not rec.quality.valid
        assert any("ESTOP" in r for r in rec.quality.reasons)
        assert_samples_are_the_twins(rec, twin.run_waveform(WAVE, RATE, TRIAL), twin)
        with pytest.raises(EmergencyStopError, match="START_WAVE refused"):
            rig.run(WAVE, trial_index=TRIAL)
        deadline = time.monotonic() + 10
        while rig.status().state != p.DeviceState.PARKED:  # released: it clears by itself
            assert time.monotonic() < deadline
            time.sleep(0.05)
        assert rig.run(WAVE, trial_index=TRIAL).quality.valid


def test_a_jammed_servo_raises_a_stall_error(twin: Twin) -> None:
    wave = Waveform(0.5, 0.6, 0.0, warmup_cycles=0, measured_cycles=2)
    with open_rig(twin, "jam_after=0.3") as rig, pytest.raises(ServoStallError) as cut:
        rig.run(wave, trial_index=TRIAL)
    rec = cut.value.recording
    assert rec is not None and not rec.quality.valid
    counts = np.rint((rec.measured_angle_rad - rec.commanded_angle_rad) * 4096 / (2 * np.pi))
    far = np.abs(counts) > 171  # 15.0 deg: docs/protocol.md, "Stall"
    assert far[-250:].all() and not far[-251]  # the 250th far sample in a row (1 kHz)
