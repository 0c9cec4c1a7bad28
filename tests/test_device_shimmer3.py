"""The Shimmer3 (LogAndStream) protocol: decoder and handshake from byte strings, then the
emulated unit end to end.

The expected bytes are built here with ``struct`` from the public firmware's definitions,
never with magcal's device model: each test names the firmware file they come from
(ShimmerResearch ``shimmer3`` repository: ``LogAndStream/shimmer_btsd.h`` for channel ids
and sensor bits, ``LogAndStream/shimmer3_common_source/Bluetooth_SD/shimmer_bt_comms.h`` for
command and response bytes, ``LogAndStream/main.c`` (``SendResponse``, ``I2C_configureChannels``,
``I2C_pollSensors``) for reply and packet layouts; ``log-and-stream-common``:
``Calibration/shimmer_calibration.{h,c}`` for the calibration block and its defaults, and
``docs/SHIMMER3_STREAMING_DATA_FORMAT.md`` for byte orders and the timestamp).
"""

import json
import math
import re
import struct
import subprocess
import sys

import numpy as np
import pytest

from magcal.device import emulator, shimmer3
from magcal.device.acquisition import Acquisition
from magcal.device.detect import detect
from magcal.device.emulator import EmulatedUnit, SampleSource, ptys_available
from magcal.device.handshake import ConnectOptions, HandshakeError
from magcal.errors import DeviceError, InputError
from magcal.recording import load_recording
from magcal.sensors import load_sensor

MAGCAL = [sys.executable, "-m", "magcal"]

# shimmer_bt_comms.h
ACK, NACK = 0xFF, 0xFE
# shimmer_btsd.h channel ids: X/Y/Z_A_ACCEL 0x00-0x02, VBATT 0x03, X/Y/Z_LSM303DLHC_MAG
# 0x07-0x09, X/Y/Z_MPU9150_GYRO 0x0A-0x0C. main.c I2C_configureChannels: the LSM303DLHC
# magnetometer is listed X, Z, Y.
DLHC_CHANNELS = (0x00, 0x01, 0x02, 0x0A, 0x0B, 0x0C, 0x07, 0x09, 0x08)
DIVIDER = 320  # 32768 / 320 = 102.4 Hz


def inquiry_reply(channels=DLHC_CHANNELS, divider=DIVIDER, config=(0, 0, 0x39, 0)) -> bytes:
    """main.c SendResponse, inquiryResponse: ACK, INQUIRY_RESPONSE 0x02, sampling rate u16
    little-endian, 4 config bytes, number of channels, buffer size (1), channel ids."""
    return struct.pack("<BBH4BBB", ACK, 0x02, divider, *config, len(channels), 1) \
        + bytes(channels)


def calibration_reply(opcode, offset, sensitivity, alignment) -> bytes:
    """shimmer_calibration.h sc_default_t: bias x/y/z and sensitivity x/y/z (uint16, sent
    big-endian: ShimCalib_reverseBiasAndSensitivityByteOrder), nine int8 alignment values
    (x100, rows); answered ACK + A_ACCEL_CALIBRATION_RESPONSE 0x12 / GYRO 0x15."""
    return struct.pack(">BB3h3h9b", ACK, opcode, *offset, *sensitivity, *alignment)


def packet(ticks, values: dict, channels=DLHC_CHANNELS, mag_big_endian=True) -> bytes:
    """main.c data buffer format: 0x00, timestamp (3 bytes, little-endian), channels in list
    order. Byte orders (SHIMMER3_STREAMING_DATA_FORMAT.md 5.1, 5.2): analog accelerometer
    uint16 little-endian; MPU9x50 gyroscope int16 big-endian; LSM303DLHC magnetometer int16
    big-endian, LSM303AHTR little-endian; VBATT uint16 little-endian."""
    out = bytearray([0x00]) + (ticks % (1 << 24)).to_bytes(3, "little")
    for cid in channels:
        if cid in (0x0A, 0x0B, 0x0C):
            out += struct.pack(">h", values[cid])
        elif cid in (0x07, 0x08, 0x09):
            out += struct.pack(">h" if mag_big_endian else "<h", values[cid])
        else:
            out += struct.pack("<H", values.get(cid, 0))
    return bytes(out)


def sample(acc=(2047, 2047, 2047), gyr=(0, 0, 0), mag=(100, -200, 300)) -> dict:
    return {0x00: acc[0], 0x01: acc[1], 0x02: acc[2], 0x0A: gyr[0], 0x0B: gyr[1],
            0x0C: gyr[2], 0x07: mag[0], 0x08: mag[1], 0x09: mag[2], 0x03: 2600}


# Calibration used by several tests, with its hand-computed physical values below.
ACCEL_CAL = calibration_reply(0x12, (2000, 2100, 2050), (80, 82, 84),
                              (0, -100, 0, -100, 0, 0, 0, 0, -100))
GYRO_CAL = calibration_reply(0x15, (10, -10, 0), (6550, 6550, 6550),
                             (0, -100, 0, -100, 0, 0, 0, 0, -100))
HEADER = inquiry_reply() + ACCEL_CAL + GYRO_CAL + bytes([ACK])  # ... and START's ACK


def stream(n, first=1000, step=DIVIDER, **kw) -> list[bytes]:
    return [packet(first + i * step, sample(mag=(i, -i, 2 * i)), **kw) for i in range(n)]


def decode(data: bytes, chunk: int | None = None):
    decoder = shimmer3.Shimmer3Decoder()
    pieces = [data] if chunk is None else [data[i:i + chunk] for i in range(0, len(data), chunk)]
    rows = [decoder.feed(p) for p in pieces] + [decoder.finish()]
    return np.vstack(rows), decoder


# -- decoder ---------------------------------------------------------------------------------
def test_unit_calibration_scales_gyro_and_accel_to_hand_computed_values():
    # c = R^-1 K^-1 (u - b) (SHIMMER3_CALIBRATION.md 7). Accelerometer: (u - b) / K =
    # (80/80, -82/82, 84/84) = (1, -1, 1); R = [[0,-1,0],[-1,0,0],[0,0,-1]] is its own
    # inverse: c = (1, -1, -1) m/s^2. Gyroscope, K = 6550/100 = 65.5 counts per deg/s:
    # (u - b) / K = (665 - 10, -1320 + 10, 131 - 0) / 65.5 = (10, -20, 2); c = (20, -10, -2).
    raw = sample(acc=(2080, 2018, 2134), gyr=(665, -1320, 131))
    rows, decoder = decode(HEADER + packet(5000, raw) + packet(5000 + DIVIDER, raw))
    assert len(rows) == 2
    np.testing.assert_allclose(rows[0, 4:7], [1.0, -1.0, -1.0], atol=1e-12)
    expected_gyro = np.radians([20.0, -10.0, -2.0])
    np.testing.assert_allclose(rows[0, 1:4], expected_gyro, atol=1e-12)
    np.testing.assert_array_equal(rows[0, 7:10], [100, -200, 300])  # raw counts, as sent
    assert decoder.device_info["calibration"] == "unit"
    assert decoder.device_info["mag_unit"] == "counts"


def test_unwritten_calibration_falls_back_to_the_documented_defaults_for_the_range():
    # ShimCalib_setDefaultKionixCalib: bias 2047, sensitivity 83; the gyro's for range code 1
    # (config byte 2 bits 1-0, +-500 deg/s) 6550 = 65.5 counts per deg/s, bias 0; both with
    # the alignment [[0,-1,0],[-1,0,0],[0,0,-1]]. RESET_CALIBRATION_VALUE leaves 0xFF bytes.
    unset = [bytes([ACK, op]) + b"\xff" * 21 for op in (0x12, 0x15)]
    header = inquiry_reply(config=(0, 0, 0x01, 0)) + b"".join(unset) + bytes([ACK])
    raw = sample(acc=(2047 + 83, 2047 - 166, 2047), gyr=(131, 0, -655))
    rows, decoder = decode(header + packet(0, raw) + packet(DIVIDER, raw))
    np.testing.assert_allclose(rows[0, 4:7], [2.0, -1.0, 0.0], atol=1e-12)  # R (1, -2, 0)
    np.testing.assert_allclose(rows[0, 1:4], np.radians([0.0, -2.0, 10.0]), atol=1e-12)
    assert decoder.device_info["calibration"] == "defaults"
    assert decoder.device_info["gyro_range_deg_s"] == "500"


@pytest.mark.parametrize("code, lsb", [(0, 131.0), (2, 32.8), (3, 16.4)])
def test_default_gyro_sensitivity_follows_the_configured_range(code, lsb):
    # ShimCalib_setDefaultMpu9X50Icm20948GyroCalib: 13100, 3280, 1640 (x100) by range code.
    header = inquiry_reply(config=(0, 0, code, 0)) + bytes([ACK])
    raw = sample(gyr=(0, 1000, 0))
    rows, _ = decode(header + packet(0, raw) + packet(DIVIDER, raw))
    assert rows[0, 1] == pytest.approx(math.radians(-1000 / lsb))


def test_channels_are_found_by_id_whatever_their_position_and_byte_order():
    # The same sample as an LSM303DLHC unit with battery voltage (VBATT 0x03 after the analog
    # accelerometer, ADC_configureChannels) and as an LSM303AHTR unit (magnetometer X, Y, Z,
    # little-endian, I2C_configureChannels / SHIMMER3_STREAMING_DATA_FORMAT.md 5.2).
    raw = sample(acc=(2100, 2000, 1900), gyr=(-300, 200, 100), mag=(-1234, 567, 89))
    with_vbatt = (0x00, 0x01, 0x02, 0x03, 0x0A, 0x0B, 0x0C, 0x07, 0x09, 0x08)
    ahtr = (0x00, 0x01, 0x02, 0x0A, 0x0B, 0x0C, 0x07, 0x08, 0x09)
    results = []
    for channels, big in ((DLHC_CHANNELS, True), (with_vbatt, True), (ahtr, False)):
        data = inquiry_reply(channels) + bytes([ACK]) + b"".join(
            packet(t, raw, channels, big) for t in (0, DIVIDER))
        rows, decoder = decode(data)
        results.append(rows)
    np.testing.assert_array_equal(results[0], results[1])
    np.testing.assert_array_equal(results[0], results[2])
    np.testing.assert_array_equal(results[0][0, 7:10], [-1234, 567, 89])
    assert decoder.device_info["mag_chip"] == "LSM303AHTR"


def test_timestamp_is_unwrapped_from_zero_across_its_24_bit_wrap():
    first = (1 << 24) - 3 * DIVIDER  # wraps after the third packet
    rows, decoder = decode(HEADER + b"".join(stream(8, first=first)))
    np.testing.assert_allclose(rows[:, 0], np.arange(8) * DIVIDER / 32768, atol=1e-12)
    assert decoder.stats.frames == 8 and decoder.stats.dropped == 0


def test_timestamp_gaps_count_dropped_samples():
    packets = stream(10)
    kept = packets[:3] + packets[6:]  # three samples never arrived
    rows, decoder = decode(HEADER + b"".join(kept))
    assert decoder.stats.dropped == 3 and len(rows) == 7
    np.testing.assert_allclose(rows[3, 0] - rows[2, 0], 4 * DIVIDER / 32768)


def test_a_packet_that_lost_bytes_is_skipped_and_the_stream_resynchronises():
    packets = stream(12)
    damaged = packets[5][:6] + packets[5][9:]  # a UART overrun: three bytes lost
    rows, decoder = decode(HEADER + b"".join(packets[:5] + [damaged] + packets[6:]))
    assert len(rows) == 11
    np.testing.assert_array_equal(rows[:, 7], [i for i in range(12) if i != 5])
    assert decoder.stats.malformed == 1 and decoder.stats.dropped == 1


def test_garbage_between_packets_is_skipped_and_every_packet_kept():
    rng = np.random.default_rng(3)
    packets, data = stream(40), bytearray(HEADER)
    for i, p in enumerate(packets):
        if i % 5 == 2:
            data += rng.integers(0, 256, int(rng.integers(1, 40)), dtype=np.uint8).tobytes()
        data += p
    rows, decoder = decode(bytes(data))
    np.testing.assert_array_equal(rows[:, 7], np.arange(40))
    assert decoder.stats.dropped == 0 and 1 <= decoder.stats.malformed <= 8


def test_replies_between_packets_are_not_data():
    # shimmer_bt_comms.h: a bare ACK (0xFF) answering STOP while streaming, and the in-stream
    # status push ACK, INSTREAM_CMD_RESPONSE 0x8A, STATUS_RESPONSE 0x71, status byte.
    packets = stream(6)
    data = HEADER + b"".join(packets[:3]) + bytes([ACK, 0x8A, 0x71, 0x12]) \
        + b"".join(packets[3:5]) + bytes([ACK]) + packets[5]
    rows, decoder = decode(data)
    assert len(rows) == 6 and decoder.stats.malformed == 0


def test_chunk_boundaries_do_not_matter():
    data = HEADER + b"".join(stream(20))
    whole, _ = decode(data)
    for chunk in (1, 7, 29):
        np.testing.assert_array_equal(decode(data, chunk)[0], whole)


def test_repeated_magnetometer_readings_are_kept_as_sent():
    same = [packet(i * DIVIDER, sample(mag=(5, 6, 7))) for i in range(4)]
    rows, _ = decode(HEADER + b"".join(same))
    np.testing.assert_array_equal(rows[:, 7:10], [[5, 6, 7]] * 4)


def test_the_packets_that_end_the_stream_are_returned_by_finish():
    # Without a checksum a packet counts once what follows it starts on the grid: the last
    # one waits for the next bytes, and the end of the stream confirms it.
    decoder = shimmer3.Shimmer3Decoder()
    assert len(decoder.feed(HEADER + b"".join(stream(5)))) == 4
    assert len(decoder.finish()) == 1 and decoder.stats.truncated == 0
    assert decoder.stats.frames == 5


def test_random_bytes_never_raise():
    rng = np.random.default_rng(0)
    decoder = shimmer3.Shimmer3Decoder()
    for _ in range(200):
        decoder.feed(rng.integers(0, 256, int(rng.integers(1, 200)), dtype=np.uint8).tobytes())
    decoder.feed(HEADER + b"".join(stream(5)))  # and it still decodes afterwards
    assert len(decoder.finish()) + decoder.stats.frames >= 4


def test_a_stream_without_its_inquiry_is_not_decoded():
    rows, decoder = decode(b"".join(stream(5)))
    assert len(rows) == 0 and decoder.stats.skipped_bytes > 0


# -- handshake -------------------------------------------------------------------------------
def firmware_replies(name=b"Shimmer_A1B2", hw=3, fw=(3, 0, 16, 9), accel=ACCEL_CAL,
                     gyro=GYRO_CAL, config=(0, 0, 0x39, 0), channels=DLHC_CHANNELS,
                     divider=DIVIDER) -> dict[int, bytes]:
    """Replies by command byte (shimmer_bt_comms.h): GET_DEVICE_VERSION 0x3F -> ACK 0x25 hw;
    GET_FW_VERSION 0x2E -> ACK 0x2F id u16, major u16, minor, patch (little-endian);
    GET_SHIMMERNAME 0x7B -> ACK 0x7A length name; SET_* and START/STOP -> ACK."""
    return {0x20: bytes([ACK]), 0x3F: bytes([ACK, 0x25, hw]),
            0x2E: bytes([ACK, 0x2F]) + struct.pack("<HHBB", *fw),
            0x7B: bytes([ACK, 0x7A, len(name)]) + name, 0x05: bytes([ACK]),
            0x08: bytes([ACK]), 0x01: inquiry_reply(channels, divider, config),
            0x13: accel, 0x16: gyro}


def drive(options: ConnectOptions, replies: dict[int, bytes], split: bool = False):
    """Run the handshake against canned replies; returns (sent commands, metadata)."""
    steps, sent = shimmer3.handshake(options), []
    exchange = next(steps)
    try:
        while True:
            sent.append(exchange.send)
            answer = replies.get(exchange.send[0], b"") if exchange.expect else b""
            reply = b""
            for end in (range(1, len(answer) + 1) if split else [len(answer)]):
                done = exchange.expect(answer[:end]) if end else None
                if done is not None:
                    reply = answer[:done]
                    break
            if not reply and exchange.expect and exchange.required:  # as run_handshake does
                raise HandshakeError(exchange.what, len(answer))
            exchange = steps.send(reply)
    except StopIteration as finished:
        return sent, finished.value


def test_handshake_sends_the_firmware_commands_in_order():
    # shimmer_bt_comms.h: STOP_STREAMING 0x20, GET_DEVICE_VERSION 0x3F, GET_FW_VERSION 0x2E,
    # GET_SHIMMERNAME 0x7B, SET_SAMPLING_RATE 0x05 + u16 little-endian (main.c), SET_SENSORS
    # 0x08 + SENSORS0..2 (shimmer_btsd.h: SENSOR_A_ACCEL 0x80 | MPU9X50 gyro 0x40 | LSM303
    # mag 0x20), INQUIRY 0x01, GET_A_ACCEL_CALIBRATION 0x13, GET_MPU9150_GYRO_CALIBRATION
    # 0x16, then the queries again with START_STREAMING 0x07.
    sent, meta = drive(ConnectOptions(), firmware_replies())
    assert sent == [b"\x20", b"\x3f", b"\x2e", b"\x7b", b"\x05\x40\x01", b"\x08\xe0\x00\x00",
                    b"\x01", b"\x13", b"\x16", b"\x01\x13\x16\x07"]
    assert meta["unit_id"] == "Shimmer_A1B2" and meta["model"] == "Shimmer3"
    assert meta["firmware"] == "LogAndStream v0.16.9"
    assert meta["rate_hz"] == "102.4" and meta["calibration"] == "unit"
    assert meta["mag_unit"] == "counts" and meta["mag_chip"] == "LSM303DLHC"
    assert meta["accel_calibration"].startswith("unit: offset=2000,2100,2050 sensitivity=80")
    assert meta["gyro_calibration"].startswith("unit: offset=10,-10,0 sensitivity=65.5,")
    assert shimmer3.farewell() == b"\x20"


def test_replies_arriving_byte_by_byte_give_the_same_handshake():
    assert drive(ConnectOptions(), firmware_replies(), split=True) == \
        drive(ConnectOptions(), firmware_replies())


@pytest.mark.parametrize("rate, command", [(None, b"\x05\x40\x01"), (204.8, b"\x05\xa0\x00"),
                                           (100.0, b"\x05\x48\x01"), (51.2, b"\x05\x80\x02")])
def test_the_rate_is_taken_to_the_nearest_divider_of_32768_hz(rate, command):
    # 32768 / 100 = 327.68: 328 gives 99.90 Hz, 327 gives 100.21 Hz.
    sent, _ = drive(ConnectOptions(rate_hz=rate), firmware_replies())
    assert sent[4] == command


@pytest.mark.parametrize("rate", [0.0, -5.0, 0.1, 40000.0, float("nan")])
def test_impossible_rates_are_refused_before_any_byte_is_sent(rate):
    with pytest.raises(InputError, match="Shimmer3 sampling rate"):
        next(shimmer3.handshake(ConnectOptions(rate_hz=rate)))


def test_listening_only_writes_no_setting():
    sent, meta = drive(ConnectOptions(configure=False), firmware_replies(divider=640))
    assert not any(s[0] in (0x05, 0x08) for s in sent)
    assert meta["rate_hz"] == "51.2"


def test_unanswered_calibration_queries_mean_the_defaults():
    replies = firmware_replies()
    del replies[0x13], replies[0x16]
    _, meta = drive(ConnectOptions(), replies)
    assert meta["calibration"] == "defaults"
    assert meta["accel_calibration"].startswith("defaults: offset=2047,2047,2047 "
                                                "sensitivity=83,83,83")


def test_a_refused_setting_names_the_cause():
    replies = firmware_replies()
    replies[0x05] = bytes([NACK])  # ShimBt_isCmdBlockedWhileSensing: it is logging
    with pytest.raises(DeviceError, match="NACK.*logging"):
        drive(ConnectOptions(), replies)


@pytest.mark.parametrize("change, match", [({"hw": 10}, "Shimmer3R"),
                                           ({"fw": (1, 0, 7, 3)}, "not LogAndStream|BtStream"),
                                           ({"channels": (0x00, 0x01, 0x02, 0x07, 0x09, 0x08)},
                                            "gyroscope")])
def test_units_this_protocol_cannot_read_are_refused(change, match):
    with pytest.raises(DeviceError, match=match):
        drive(ConnectOptions(configure=False), firmware_replies(**change))


def test_another_protocol_answering_is_no_answer():
    replies = firmware_replies()
    replies[0x3F] = b"\xfa\xff\x3f\x00"  # an Xbus message
    with pytest.raises(HandshakeError, match="device version"):
        drive(ConnectOptions(), replies)


def test_a_reply_among_data_packets_is_found():
    # Packets still in flight come before the answer (SHIMMER3_BT_COMMUNICATION_PROTOCOL.md
    # 6.3: replies are queued between packets).
    replies = firmware_replies()
    replies[0x3F] = b"".join(stream(2)) + replies[0x3F] + b"".join(stream(1))
    steps = shimmer3.probe()
    assert next(steps).send == b"\x20"  # stop streaming first
    version = steps.send(bytes([ACK]))
    end = version.expect(replies[0x3F])
    assert replies[0x3F][end - 3:end] == bytes([ACK, 0x25, 3])


# -- the device model against the firmware's bytes ------------------------------------------
def test_device_model_answers_as_the_firmware_does():
    device = shimmer3.Shimmer3Device(seed=2, name="LeftThigh")
    assert device.receive(b"\x3f") == bytes([ACK, 0x25, 3])
    assert device.receive(b"\x7b") == bytes([ACK, 0x7A, 9]) + b"LeftThigh"
    assert device.receive(b"\x05\xa0") == b"" and device.receive(b"\x00") == bytes([ACK])
    assert device.rate_hz == pytest.approx(204.8)
    assert device.receive(b"\x08\xe0\x00\x00\x01") == bytes([ACK]) + inquiry_reply(
        divider=160, config=(0, 0, 0x20 | 7 << 2 | 1, 0))
    assert device.receive(b"\x99") == b""  # an unknown byte: silently dropped
    assert device.receive(b"\x07") == bytes([ACK]) and device.streaming
    assert device.receive(b"\x05\x40\x01") == bytes([NACK])  # blocked while sensing


def test_device_model_packets_decode_to_what_it_was_given():
    device = shimmer3.Shimmer3Device(seed=5, mag_chip="LSM303AHTR", mag_chip_rate_hz=50.0)
    header = device.receive(b"\x08\xe0\x00\x00\x05\xa0\x00\x01\x13\x16\x07")
    t = np.arange(41) / device.rate_hz
    gyr = np.column_stack([np.sin(t), np.cos(t), t]) * 2.0
    acc = np.column_stack([np.cos(t), np.sin(t), 9.0 + t])
    mag = np.column_stack([300 * np.sin(t), 200 * np.cos(t), 100 + t])
    rows, decoder = decode(header + b"".join(device.frames(t, gyr, acc, mag)))
    assert decoder.device_info["calibration"] == "unit" and len(rows) == 41
    np.testing.assert_allclose(rows[:, 0], t, atol=1e-4)
    np.testing.assert_allclose(rows[:, 1:4], gyr, atol=math.radians(1 / 60))
    np.testing.assert_allclose(rows[:, 4:7], acc, atol=1 / 75)
    fresh = np.floor(t * 50.0) != np.floor(np.r_[-1, t[:-1]] * 50.0)  # a new chip reading
    np.testing.assert_array_equal(rows[fresh, 7:10], np.rint(mag[fresh]))
    assert 0 < np.sum(~fresh) and np.all(rows[~fresh, 7:10] == rows[np.flatnonzero(~fresh) - 1,
                                                                     7:10])


# -- end to end: the emulated unit over ptys and loopback sockets ----------------------------
RATES = (102.4, 204.8)
TRANSPORTS = [t for t in ("pty", "socket") if t == "socket" or ptys_available()]


@pytest.fixture(autouse=True)
def patient_emulator(monkeypatch):
    """A loaded machine may hold the reader back for more than the emulator's usual second
    before it closes its port at the end of a stream (unread bytes are then lost): wait."""
    monkeypatch.setattr(emulator, "DRAIN_TIMEOUT_S", 15.0)


def decoded(acq) -> int:
    """Packets the acquisition's decoder decoded (the last one only at the end: the decoder
    confirms a packet by the bytes after it, there is no checksum)."""
    return acq._decoder.stats.frames


def expected_rows(rate, seed, n, **device_options) -> np.ndarray:
    """What the emulated unit sends, decoded without a port: the same motion through a fresh
    device model of the same seed, configured as the handshake configures it."""
    device = shimmer3.Shimmer3Device(rate, seed, **device_options)
    header = device.receive(b"\x05" + struct.pack("<H", shimmer3.divider_for(rate))
                            + b"\x08\xe0\x00\x00\x01\x13\x16\x07")
    source = SampleSource(load_sensor("shimmer3"), device.rate_hz, seed)
    return decode(header + b"".join(device.frames(*source.take(n))))[0]


def recorded(acq) -> np.ndarray:
    samples = acq.buffer.drain()
    return np.column_stack([samples.time, samples.gyr, samples.acc, samples.mag])


def kinds(acq) -> list[str]:
    out = []
    while not acq.events.empty():
        out.append(acq.events.get_nowait())
    return out


@pytest.mark.parametrize("transport", TRANSPORTS)
@pytest.mark.parametrize("rate", RATES)
def test_every_packet_arrives_exactly_at_the_configured_rate(rate, transport):
    acq = Acquisition.simulated("shimmer3", rate, seconds=1.5, seed=4, transport=transport)
    with acq:
        assert acq.wait(20)
    got, unit = recorded(acq), acq.emulator.stats
    assert unit.sent > rate and decoded(acq) == len(got) == unit.sent  # after the handshake
    np.testing.assert_array_equal(got, expected_rows(rate, 4, unit.sent)[:len(got)])
    np.testing.assert_allclose(np.diff(got[:, 0]), 1 / rate, rtol=1e-9)
    assert acq.stats.malformed == acq.stats.dropped == acq.stats.truncated == 0
    info = acq.device_info
    assert info["rate_hz"] == f"{rate:g}" and info["model"] == "Shimmer3"
    assert info["calibration"] == "unit" and info["mag_unit"] == "counts"
    assert info["unit_id"] == "Shimmer_0004"
    assert [e.kind for e in kinds(acq)][-2:] == ["connected", "disconnected"]


# Lost packets with packets that lost bytes (a UART overrun), or with line noise between
# packets. (Both next to each other cannot be told apart without a checksum: a damaged packet
# followed by noise looks like a whole one followed by noise.)
@pytest.mark.parametrize("transport", TRANSPORTS)
@pytest.mark.parametrize("faults", [{"drop": 0.04, "bad_crc": 0.05}, {"drop": 0.04,
                                                                       "garbage": 0.05}])
def test_lost_and_corrupt_packets_are_counted_and_every_good_one_kept(transport, faults):
    rate = 204.8
    acq = Acquisition.simulated("shimmer3", rate, seconds=3.0, seed=7, transport=transport,
                                **faults)
    with acq:
        assert acq.wait(20)
    got, unit, decoder = recorded(acq), acq.emulator.stats, acq._decoder.stats
    assert unit.dropped > 0 and unit.corrupted + unit.garbage_bursts > 0
    assert len(got) == decoder.frames == unit.sent - unit.corrupted  # every good one, no other
    expected = expected_rows(rate, 7, unit.sent + unit.dropped)
    first = next(i for i in range(20) if np.array_equal(got[0, 1:], expected[i, 1:]))
    index = np.rint(got[:, 0] * rate).astype(int) + first  # the packet of each timestamp
    np.testing.assert_array_equal(got[:, 1:], expected[index, 1:])
    # Lost and damaged packets leave timestamp gaps: each in the recorded span is counted.
    gaps = index[-1] - index[0] + 1 - len(got)
    assert gaps > 0 and gaps <= decoder.dropped <= unit.dropped + unit.corrupted
    assert 1 <= decoder.malformed <= unit.corrupted + unit.garbage_bursts


def test_a_unit_left_streaming_is_stopped_and_recorded_from_its_first_packet():
    acq = Acquisition.simulated("shimmer3", 102.4, seconds=2.0, seed=1,
                                device_options={"streaming": True})
    with acq:
        assert acq.wait(20)
    got = recorded(acq)
    assert len(got) > 100 and got[0, 0] == 0.0
    np.testing.assert_allclose(np.diff(got[:, 0]), 1 / 102.4, rtol=1e-9)
    assert acq.stats.malformed == acq.stats.dropped == 0


def test_listening_keeps_the_units_own_rate_and_channels():
    unit = EmulatedUnit("shimmer3", 51.2, seconds=2.0, seed=2,
                        device_options={"calibrated": False}).start(paused=True)
    acq = Acquisition(unit.port, "shimmer3", unit.sensor, configure=False)
    acq.emulator = unit
    with acq:
        assert acq.wait(20)
    got, info = recorded(acq), acq.device_info
    assert info["rate_hz"] == "51.2" and info["calibration"] == "defaults"
    assert info["channels"] == "00 01 02 03 0a 0b 0c 07 09 08"  # battery voltage too
    assert decoded(acq) == len(got) == unit.stats.sent
    np.testing.assert_allclose(np.diff(got[:, 0]), 1 / 51.2, rtol=1e-9)


@pytest.mark.parametrize("options, said", [({"answers": False}, "no answer to device version"),
                                           ({"logging": True}, "NACK")])
def test_a_unit_that_does_not_answer_or_refuses_fails_with_one_message(options, said):
    acq = Acquisition.simulated("shimmer3", 102.4, seconds=3.0, device_options=options)
    with acq:
        assert acq.wait(20)
    failed = [e for e in kinds(acq) if e.kind == "failed"]
    assert len(failed) == 1 and said in failed[0].message
    assert "Shimmer3 (LogAndStream)" in failed[0].message and acq.stats.samples == 0


@pytest.mark.parametrize("transport", TRANSPORTS)
@pytest.mark.parametrize("rate", RATES)
def test_emulate_and_record_from_the_command_line(tmp_path, rate, transport):
    output = tmp_path / "rec.csv"
    proc = subprocess.Popen([*MAGCAL, "emulate", "--protocol", "shimmer3", "--rate", str(rate),
                             "--seconds", "20", "--seed", "3", "--transport", transport],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        port = proc.stdout.readline().strip()
        out = subprocess.run([*MAGCAL, "record", "--port", port, "--protocol", "shimmer3",
                              "--rate", str(rate), "--seconds", "2", "-o", str(output)],
                             capture_output=True, text=True, timeout=60)
    finally:
        proc.terminate()
        proc.communicate(timeout=10)
    assert out.returncode == 0, out.stderr
    rec = load_recording(output)
    meta = rec.meta
    assert meta["protocol"] == "shimmer3" and meta["model"] == "Shimmer3"
    assert meta["rate_hz"] == f"{rate:g}" and meta["calibration"] == "unit"
    assert meta["mag_unit"] == "counts" and meta["unit_id"] == "Shimmer_0003"
    assert meta["accel_calibration"].startswith("unit: offset=")
    assert len(rec) >= 1.5 * rate
    np.testing.assert_allclose(np.diff(rec.time), 1 / rate, atol=2e-6)  # 6 decimals
    index = np.rint(rec.time * rate).astype(int)
    np.testing.assert_array_equal(index, np.arange(len(rec)))  # no packet missing


@pytest.mark.parametrize("streaming", [False, True])
def test_detect_names_the_shimmer3_and_its_id(streaming):
    with EmulatedUnit("shimmer3", 102.4, seed=6, device_options={"streaming": streaming}) as unit:
        found = detect(unit.port, timeout_s=5)
    assert found.protocol == "shimmer3" and found.device_info["unit_id"] == "Shimmer_0006"
    assert "Shimmer3 (LogAndStream)" in found.message and "Shimmer_0006" in found.message


@pytest.mark.slow
def test_a_calibration_motion_recorded_from_the_emulated_shimmer3_calibrates(tmp_path):
    # The 60 s motion of seed 0 played 5x faster; the unit's clock still counts 102.4 Hz.
    # Recorded until the unit closes its port; sample counts, never elapsed time.
    link, output, profile = tmp_path / "unit", tmp_path / "rec.csv", tmp_path / "p.json"
    unit = subprocess.Popen([*MAGCAL, "emulate", "--protocol", "shimmer3", "--rate", "102.4",
                             "--time-scale", "5", "--seconds", "13", "--link", str(link)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert unit.stdout.readline().strip() == str(link)
    done = subprocess.run([*MAGCAL, "record", "--port", str(link), "--protocol", "shimmer3",
                           "-o", str(output)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    _, err = unit.communicate(timeout=10)
    sent = int(re.search(r"sent (\d+) frames", err).group(1))
    recording = load_recording(output)
    assert 2000 <= len(recording) == sent
    np.testing.assert_allclose(np.diff(recording.time), 1 / 102.4, atol=2e-6)
    out = subprocess.run([*MAGCAL, "calibrate", str(output), "--method", "1", "-o", str(profile)],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    offset = json.loads(profile.read_text())["calibration"]["offset"]
    np.testing.assert_allclose(offset, [-1003, -872, -1098], atol=10)  # the simulated unit's
