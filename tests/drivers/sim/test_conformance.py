"""One protocol conformance suite, run on every device: the Python simulated firmware behind
``sim://`` (in real time) and the compiled firmware behind ``simavr://`` (the ELF on
libsimavr, fed by the twin).

Each test speaks docs/protocol.md byte for byte through a pyserial port and checks the
device's answers against the spec and against closed forms: replies echo the command's
type and seq, refusals carry the documented codes, samples sit exactly on the ``k / rate``
grid, the commanded angle is each shape's ``offset + A shape(f t)`` (drivers.waveform), the
sync flags sit at samples 0, N, 2N, ... (and the LED's edges 120 ms apart on the compiled
one), the watchdog ends a wave after 1 s of host silence measured on the device's own
clock. The e-stop and the stall: test_conformance_faults.py. The last tests drive the
unchanged host driver (``SerialRig``) end to end, including a 10-bit device.
"""

from __future__ import annotations

import itertools
import math
import struct
import time
from collections.abc import Iterator

import numpy as np
import pytest
import serial

import drivers.rig  # noqa: F401  (registers the sim:// and simavr:// handlers)
from drivers import protocol as p
from drivers.calibration import PressureCalibration, RigCalibration
from drivers.errors import ProtocolError
from drivers.rig import RigSettings, SerialRig
from drivers.sim.twin import Twin
from drivers.waveform import SHAPES, Waveform, triangle
from tests.testing.cosim import require_simavr
from tests.testing.wire import (
    DEVICES,
    WAIT_S,
    Device,
    Wire,
    close_device,
    counts_of,
    data_rows,
    fresh_wire,
    open_device,
    play,
    start,
)

SEED = 1


@pytest.fixture(scope="module", params=sorted(DEVICES))
def device(request: pytest.FixtureRequest) -> Iterator[Device]:
    dev = open_device(request.param)
    yield dev
    close_device(dev)


@pytest.fixture
def wire(device: Device) -> Wire:
    return fresh_wire(device)


# ---------------------------------------------------------------------------- identify


def test_identify_names_version_layout_and_bits(device: Device, wire: Wire) -> None:
    ident = p.unpack_identity(wire.ack(p.Msg.IDENTIFY))
    assert ident.protocol_version == 2
    assert ident.channels == ("p1", "p2", "p3")
    # shapes, sync output, e-stop input, stall detection; no position channel; one servo
    assert (ident.capabilities, ident.servos) == (0x0F, 1)
    assert ident.adc_bits == device.adc_bits
    assert ident.max_rate_hz >= 1000
    assert ident.firmware
    status = wire.status()
    assert (status.state, status.rate_hz, status.watchdog_ms) == (p.DeviceState.PARKED, 1000, 1000)
    assert status.servo_counts == 2048


# ---------------------------------------------------------------------------- refusals


@pytest.mark.parametrize(
    "msg,payload,code",
    [
        (0x42, b"", p.ErrorCode.UNKNOWN_COMMAND),
        (p.Msg.IDENTIFY, b"\x00", p.ErrorCode.BAD_LENGTH),
        (p.Msg.START_WAVE, b"\x00" * 19, p.ErrorCode.BAD_LENGTH),
        (p.Msg.SET_RATE, struct.pack("<H", 0), p.ErrorCode.BAD_ARGUMENT),
        (p.Msg.SET_RATE, struct.pack("<H", 5000), p.ErrorCode.BAD_ARGUMENT),
        (p.Msg.TARE, p.TARE_STRUCT.pack(0, 0), p.ErrorCode.BAD_ARGUMENT),
        (p.Msg.START_WAVE, p.pack_wave_start(p.WaveStart(1.0, 2.0, 0.0, 0, 1, 0)), 3),
        (p.Msg.START_WAVE, p.pack_wave_start(p.WaveStart(math.nan, 0.1, 0, 0, 1, 0)), 3),
        (p.Msg.START_WAVE, p.pack_wave_start(p.WaveStart(1.0, 0.1, 0, 0, 0, 0)), 3),
        (p.Msg.START_WAVE, p.pack_wave_start(p.WaveStart(50.0, 0.1, 0, 0, 1, 0)), 3),
        # version 2: an unknown shape, a rise fraction outside (0, 1), a v1-sized payload
        (p.Msg.START_WAVE, p.pack_wave_start(p.WaveStart(1.0, 0.1, 0, 0, 1, 0, 3)), 3),
        (p.Msg.START_WAVE, p.pack_wave_start(p.WaveStart(1.0, 0.1, 0, 0, 1, 0, 2, 0.0)), 3),
        (p.Msg.START_WAVE, p.pack_wave_start(p.WaveStart(1.0, 0.1, 0, 0, 1, 0, 2, 1.0)), 3),
        (p.Msg.START_WAVE, p.pack_wave_start(p.WaveStart(1.0, 0.1, 0, 0, 1, 0, 1, math.nan)), 3),
        (p.Msg.START_WAVE, p.pack_wave_start(p.WaveStart(1.0, 0.1, 0, 0, 1, 0), 1), 2),
    ],
)
def test_bad_commands_are_refused_with_the_documented_code(
    wire: Wire, msg: int, payload: bytes, code: int
) -> None:
    assert wire.nak_code(msg, payload) == code
    assert wire.status().state == p.DeviceState.PARKED  # nothing started


# Every command's payload size (docs/protocol.md section 4), one byte short and one over.
SIZES = {
    p.Msg.IDENTIFY: 0,
    p.Msg.TARE: 6,
    p.Msg.SET_RATE: 2,
    p.Msg.START_WAVE: 27,
    p.Msg.STOP: 0,
    p.Msg.PARK: 0,
    p.Msg.STATUS: 0,
    p.Msg.HEARTBEAT: 0,
}
WRONG_SIZES = [(m, n + d) for m, n in SIZES.items() for d in (-1, 1) if n + d >= 0]


@pytest.mark.parametrize("msg,size", [*WRONG_SIZES, (p.Msg.STATUS, 40), (p.Msg.START_WAVE, 255)])
def test_every_wrong_payload_size_is_refused_bad_length(wire: Wire, msg: int, size: int) -> None:
    # 255 bytes is beyond the compiled firmware's receive buffer: it counts the frame to
    # its CRC all the same, and refuses it (once, with the frame's own type and seq).
    reply, before = wire.command(msg, bytes(range(size)))
    assert reply.type == p.Msg.NAK
    data = p.unpack_ack(reply.payload)[2]
    code, text = p.unpack_error(data)
    assert (code, len(data)) == (p.ErrorCode.BAD_LENGTH, 2 + len(text.encode()))
    assert not [f for f in before if f.type in (p.Msg.ACK, p.Msg.NAK)]
    assert wire.status().state == p.DeviceState.PARKED


@pytest.mark.parametrize("msg", [0x00, 0x09, 0x7F, 0x80, 0xFF])
def test_unknown_types_are_refused_with_their_type_and_seq(wire: Wire, msg: int) -> None:
    reply, _ = wire.command(msg, b"\x01" * 40)  # any payload, even one too long to keep
    assert reply.type == p.Msg.NAK
    assert p.unpack_error(p.unpack_ack(reply.payload)[2])[0] == p.ErrorCode.UNKNOWN_COMMAND


def test_stop_park_and_heartbeat_when_idle(wire: Wire) -> None:
    for msg in (p.Msg.STOP, p.Msg.PARK):
        reply, before = wire.command(msg)
        assert reply.type == p.Msg.ACK and p.unpack_ack(reply.payload)[2] == b""
        assert not [f for f in before if f.type == p.Msg.WAVE_DONE]  # no wave to end
    status = p.unpack_status(wire.ack(p.Msg.HEARTBEAT))  # a status block, as STATUS's
    assert (status.state, status.servo_counts) == (p.DeviceState.PARKED, 2048)


def test_busy_while_a_wave_plays(wire: Wire) -> None:
    start(wire, p.WaveStart(1.0, 0.1, 0.0, 0, 2, 7))
    assert wire.nak_code(p.Msg.SET_RATE, p.RATE_STRUCT.pack(500)) == p.ErrorCode.BUSY
    assert wire.nak_code(p.Msg.TARE, p.TARE_STRUCT.pack(0, 10)) == p.ErrorCode.BUSY
    wave = p.pack_wave_start(p.WaveStart(1.0, 0.1, 0.0, 0, 1, 8))
    assert wire.nak_code(p.Msg.START_WAVE, wave) == p.ErrorCode.BUSY
    assert wire.status().state == p.DeviceState.WAVE


# ---------------------------------------------------------------------------- framing


def test_corrupt_host_frames_are_dropped_and_counted(wire: Wire) -> None:
    before = wire.status().host_frames_rejected
    bad = bytearray(p.encode_frame(p.Msg.PARK, 7))
    bad[-1] ^= 0x01  # the CRC
    wire.port.write(bytes(bad))
    assert [f for f in wire.quiet(0.3) if f.type != p.Msg.DATA] == []  # no reply at all
    # A corrupted length byte must not hold the next command hostage until 200 bytes came.
    long = bytearray(p.encode_frame(p.Msg.HEARTBEAT, 8))
    long[2] = 200
    wire.port.write(b"\x00\x13\xa5" + bytes(long))  # noise, a stray sync byte, then the lie
    t = time.monotonic()
    ident = p.unpack_identity(wire.ack(p.Msg.IDENTIFY))
    assert ident.protocol_version == 2 and time.monotonic() - t < WAIT_S
    assert wire.status().host_frames_rejected == before + 2


def test_a_retry_is_answered_again_not_executed_twice(wire: Wire) -> None:
    wave = p.pack_wave_start(p.WaveStart(4.0, 0.1, 0.0, 0, 1, 11))  # 250 samples
    first, _ = wire.command(p.Msg.START_WAVE, wave, seq=500)
    again, between = wire.command(p.Msg.START_WAVE, wave, seq=500)  # a retry: same seq
    assert again == first  # the very same frame, device seq included
    frames = between + wire.read_until(lambda f: f.type == p.Msg.WAVE_DONE)
    done = p.unpack_wave_done(frames[-1].payload)
    assert (done.tag, done.samples, done.reason) == (11, 250, p.WaveEnd.COMPLETED)
    assert len([f for f in frames if f.type == p.Msg.DATA]) == 250  # one wave, not two


@pytest.mark.parametrize("msg", [p.Msg.IDENTIFY, p.Msg.STATUS, p.Msg.SET_RATE])
def test_a_retry_of_any_reply_is_the_same_frame(wire: Wire, msg: int) -> None:
    # IDENTIFY's ACK is the longest frame the device sends (its firmware id).
    payload = p.RATE_STRUCT.pack(1000) if msg == p.Msg.SET_RATE else b""
    first, _ = wire.command(msg, payload, seq=600)
    again, _ = wire.command(msg, payload, seq=600)
    assert again == first


def test_host_sequence_numbers_wrap(wire: Wire) -> None:
    for seq in (0xFFFE, 0xFFFF, 0x0000, 0x0001):
        reply, _ = wire.command(p.Msg.STATUS, seq=seq)
        assert reply.type == p.Msg.ACK and p.unpack_ack(reply.payload)[:2] == (p.Msg.STATUS, seq)
    # Same seq, another type: a new command, executed (retries match type and seq).
    reply, _ = wire.command(p.Msg.IDENTIFY, seq=0x0001)
    assert reply.type == p.Msg.ACK
    seqs = wire.device_seqs
    assert all((b - a) & 0xFFFF == 1 for a, b in itertools.pairwise(seqs))


# ---------------------------------------------------------------------------- waves


@pytest.mark.parametrize("rate", [1000, 500])
def test_a_wave_streams_the_triangle_on_the_sample_grid(wire: Wire, rate: int) -> None:
    wire.ack(p.Msg.SET_RATE, p.RATE_STRUCT.pack(rate))
    # float32-exact parameters: what the device decodes is what the closed form uses.
    wave = p.WaveStart(4.0, 0.25, 0.125, 0, 2, 21)
    t0, n, data, done = play(wire, wave)
    assert n == round(2 / 4.0 * rate)
    assert (done.tag, done.samples, done.reason) == (21, n, p.WaveEnd.COMPLETED)
    rows = np.array([p.DATA_STRUCT.unpack(f.payload) for f in data], dtype=np.int64)
    assert rows.shape[0] == n  # every sample, no gaps
    k = np.arange(n)
    np.testing.assert_array_equal(rows[:, 0], (t0 + k * (1_000_000 // rate)) & 0xFFFFFFFF)
    expected = counts_of(0.125 + 0.25 * triangle(4.0 * k / rate))
    assert np.max(np.abs(rows[:, 1] - expected)) <= 1  # commanded: the closed form, +-1 count
    status = wire.status()
    assert status.state == p.DeviceState.IDLE
    # Holding the wave's end, its offset (the simulated firmware: its last sample, one step
    # of 4 A f / rate short of it).
    step = 4 * 0.25 * 4.0 / rate * 4096 / (2 * math.pi)
    assert abs(status.servo_counts - counts_of(np.array(0.125))) <= step + 1


@pytest.mark.parametrize(
    "shape,rise", [(p.Shape.SINE, 0.5), (p.Shape.ASYMMETRIC, 0.25), (p.Shape.ASYMMETRIC, 0.75)]
)
def test_each_shape_streams_the_hosts_waveform(wire: Wire, shape: p.Shape, rise: float) -> None:
    # drivers.waveform's function of the shape is the reference (float32-exact parameters).
    wave = p.WaveStart(4.0, 0.25, 0.125, 0, 2, 22, shape, rise)
    _t0, n, data, done = play(wire, wave)
    assert n == 500 and (done.samples, done.reason) == (n, p.WaveEnd.COMPLETED)
    rows = data_rows(data)
    assert rows.shape[0] == n
    k = np.arange(n)
    reference = Waveform(4.0, 0.25, 0.125, 0, 2, SHAPES[shape], rise).angle(k / 1000)
    assert np.max(np.abs(rows[:, 1] - counts_of(reference))) <= 1  # +-1 count (0.088 deg)
    # No flags without a sync asked for; no position channel on the tank rig.
    assert not rows[:, 7].any() and (rows[:, 8] == p.POSITION_NOT_AVAILABLE).all()


def test_the_sync_output_is_lit_at_the_stated_samples(device: Device, wire: Wire) -> None:
    probe = getattr(device.port, "probe", None)
    c0 = probe()["cycles"] if probe else 0  # the edge log is a ring: this wave's only
    wave = p.WaveStart(2.0, 0.1, 0.0, 0, 1, 23, sync_every=120)  # 500 samples
    _t0, n, data, _done = play(wire, wave)
    flags = data_rows(data)[:, 7]
    assert len(flags) == n
    np.testing.assert_array_equal(np.flatnonzero(flags & p.SampleFlag.SYNC), range(0, n, 120))
    assert not (flags & p.SampleFlag.ESTOP).any()
    if probe:  # the compiled firmware: the LED on D7 itself, as the harness saw its edges
        rises = np.array([c for c in probe()["sync_rises"] if c >= c0], dtype=np.int64)
        assert len(rises) == len(range(0, n, 120))  # once per lit sample, not more
        # 120 samples apart at 1 kHz (16 MHz cycles), within the main loop's latency
        np.testing.assert_allclose(np.diff(rises) / 16e6, 0.120, atol=100e-6)


@pytest.mark.parametrize("how", ["stop", "park"])
def test_stop_holds_and_park_centres(device: Device, wire: Wire, how: str) -> None:
    t0, n = start(wire, p.WaveStart(1.0, 0.25, 0.0, 0, 3, 31))
    wire.read_until(
        lambda f: f.type == p.Msg.DATA and p.DATA_STRUCT.unpack(f.payload)[0] > t0 + 300_000
    )
    msg = p.Msg.STOP if how == "stop" else p.Msg.PARK
    _, before = wire.command(msg)
    (done,) = [p.unpack_wave_done(f.payload) for f in before if f.type == p.Msg.WAVE_DONE]
    assert done.reason == (p.WaveEnd.STOPPED if how == "stop" else p.WaveEnd.PARKED)
    assert 300 <= done.samples < n
    status = wire.status()
    if how == "stop":
        assert status.state == p.DeviceState.IDLE and status.servo_counts != 2048
    else:
        assert status.state == p.DeviceState.PARKED and status.servo_counts == 2048
        if hasattr(device.port, "probe"):  # the pulse on the pin, not only the firmware's word
            wire.quiet(0.05)
            assert device.port.probe()["pulse_us"] == pytest.approx(1500.0, abs=0.5)


def test_watchdog_parks_after_one_second_of_host_silence(device: Device, wire: Wire) -> None:
    t0, _n = start(wire, p.WaveStart(1.0, 0.25, 0.0, 0, 5, 41))  # 5 s: far longer than 1 s
    frames = wire.read_until(lambda f: f.type == p.Msg.ERROR)  # the host says nothing
    (done,) = [p.unpack_wave_done(f.payload) for f in frames if f.type == p.Msg.WAVE_DONE]
    assert done.reason == p.WaveEnd.WATCHDOG
    assert p.unpack_error(frames[-1].payload)[0] == p.ErrorCode.WATCHDOG
    # Measured on the device's clock: from the last host frame (START_WAVE, answered just
    # before sample 0 at t0) to the end of the wave.
    silence_s = ((done.t_end_us - t0) & 0xFFFFFFFF) / 1e6
    # simavr://: the simulated clock, checked at every sample. sim://: the wall clock,
    # checked whenever the port is polled, so a busy host shows in it.
    limit = 1.01 if device.kind == "simavr" else 1.25
    assert 1.0 - 0.002 <= silence_s <= limit
    status = wire.status()
    assert (status.state, status.servo_counts, status.last_error) == (
        p.DeviceState.PARKED,
        2048,
        p.ErrorCode.WATCHDOG,
    )
    if hasattr(device.port, "probe"):
        assert device.port.probe()["pulse_us"] == pytest.approx(1500.0, abs=0.5)


# ---------------------------------------------------------------------------- tare


def rest(wire: Wire, seconds: float) -> None:
    """Stay parked for ``seconds`` of the device's own clock (a co-simulation may run slower
    than the wall clock), so a tentacle still ringing after the previous test comes to rest."""
    start_us = wire.status().uptime_us
    deadline = time.monotonic() + 20 * seconds
    while ((wire.status().uptime_us - start_us) & 0xFFFFFFFF) < seconds * 1e6:
        assert time.monotonic() < deadline, "the device's clock stopped"
        wire.quiet(0.1)


def test_tare_averages_the_rest_signal(device: Device, wire: Wire) -> None:
    twin = Twin.from_preset("dragonskin", seed=SEED)
    # A tare is of the rest signal: after the previous test's wave (the watchdog's, cut at
    # 1 s) the tentacle rings on in the water, and its thrust would bias the load zero.
    rest(wire, 3.0)
    load, *pressure = p.TARE_ACK_STRUCT.unpack(wire.ack(p.Msg.TARE, p.TARE_STRUCT.pack(3, 200)))
    # The twin's load-cell zero, with 200 samples of 0.02 N noise (855 counts) averaged.
    assert load == pytest.approx(twin.load_offset_counts, abs=500)
    # At rest the voids hold atmospheric pressure plus each seal's offset; the drift
    # (0.15 kPa) and an LSB of a 10-bit ADC (0.11 kPa) are the tolerance.
    cal = PressureCalibration(adc_bits=device.adc_bits)
    at_rest = twin.params.atmospheric_kpa + twin.seal_offsets_kpa
    np.testing.assert_allclose(cal.to_kpa(np.array(pressure)), at_rest, atol=0.7)
    assert wire.status().state == p.DeviceState.PARKED


# ---------------------------------------------------------------------------- the driver


def rig_for(device: Device, bits: int | None = None) -> SerialRig:
    cal = RigCalibration(pressure=PressureCalibration(adc_bits=bits or device.adc_bits))
    # Wall-clock patience for a co-simulation slower than real time on a busy machine.
    settings = RigSettings(stall_timeout_s=2.0, stall_abort_s=10.0, command_timeout_s=1.0)
    return SerialRig(device.port, cal, settings=settings)


def test_the_driver_records_a_trial_end_to_end(device: Device, wire: Wire) -> None:
    wave = Waveform(2.0, 0.25, 0.0, warmup_cycles=1, measured_cycles=2)
    with rig_for(device) as rig:
        assert rig.identity is not None and rig.identity.adc_bits == device.adc_bits
        rig.tare(trial_index=5)
        rec = rig.run(wave, trial_index=5)
    q = rec.quality
    assert q.valid, q.reasons
    assert (q.frames_expected, q.frames_received, q.frames_dropped) == (1500, 1500, 0)
    np.testing.assert_allclose(rec.t_s, np.arange(1500) / 1000.0, atol=1e-9)
    np.testing.assert_allclose(
        rec.commanded_angle_rad, wave.angle(rec.t_s), atol=2 * math.pi / 4096
    )
    # The servo follows its goal (2 Hz, 0.25 rad: within its speed) closely once started.
    steady = rec.t_s >= 0.5
    assert np.max(np.abs(rec.measured_angle_rad - rec.commanded_angle_rad)[steady]) < 0.1
    # Pressures at about atmospheric, through the device's own ADC width.
    assert np.all((rec.pressure_kpa > 97.0) & (rec.pressure_kpa < 106.0))
    assert np.ptp(rec.pressure_kpa[steady], axis=0).max() > 0.3  # the bending shows
    assert rec.truth is not None and 0.0 <= rec.truth.twi <= 1.0


def test_a_calibration_for_another_adc_width_is_refused(device: Device, wire: Wire) -> None:
    other = 12 if device.adc_bits == 10 else 10
    with pytest.raises(ProtocolError, match=f"{device.adc_bits} bits"):
        rig_for(device, bits=other)


def test_a_servo_without_its_wiper_reads_not_available() -> None:
    # The compiled firmware with A0 pulled to 0 V (no potentiometer modification): DATA
    # says "not measured" (0xFFFF) and the host neither invents an angle nor scores it.
    require_simavr()
    port = serial.serial_for_url("simavr://dragonskin?seed=1&wiper=0", timeout=0.02)
    try:
        with rig_for(Device("simavr", port, 10)) as rig:
            rec = rig.run(Waveform(4.0, 0.2, 0.0, warmup_cycles=0, measured_cycles=1))
    finally:
        port.shutdown()
    assert rec.quality.frames_received == 250
    np.testing.assert_array_equal(rec.measured_angle_rad, rec.commanded_angle_rad)
    assert not rec.quality.valid
    assert any("no potentiometer" in r for r in rec.quality.reasons)


@pytest.mark.parametrize(
    "url,word",
    [
        ("simavr://dragonskin?seed=x", "seed"),
        ("simavr://dragonskin?seed=-1", "seed"),
        ("simavr://dragonskin?wiper=2", "wiper"),
        ("simavr://dragonskin?bogus=1", "bogus"),
        ("simavr://?seed=1", "preset"),
        ("simavr://dragonskn?seed=1", "did you mean 'dragonskin'"),  # a known preset only
        ("simavr://dragonskin?seed=1&seed=2", "given 2 times"),
    ],
)
def test_bad_simavr_urls_name_the_option(url: str, word: str) -> None:
    from drivers.sim.protocol_simavr import parse_simavr_url

    with pytest.raises(ValueError, match=word):
        parse_simavr_url(url)
