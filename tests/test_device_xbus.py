"""The Xsens MTi protocol (``xsens-mtdata2``) against bytes built independently of our encoder.

Where the expected bytes come from:

* **MT Low-Level Communication Protocol document** (Xsens/Movella): the message layout
  ``FA | BID FF | MID | LEN | DATA | CHECKSUM``, LEN 0xFF followed by a 2-byte extended length,
  the checksum rule (the sum of every byte after FA is 0 modulo 256), and its examples of
  complete messages: GoToConfig ``FA FF 30 00 D1``, GoToMeasurement ``FA FF 10 00 F1``,
  ReqDID ``FA FF 00 00 01``, GoToConfigAck ``FA FF 31 00 D0``.
* **MID and XDI values and error codes** as defined in the BSD-licensed ethz-asl
  ``ethzasl_xsens_driver`` (``mtdef.py``) and Xsens' public ``xspublic`` headers: MIDs ReqDID
  0x00 / DeviceID 0x01, GoToMeasurement 0x10, ReqProductCode 0x1C / ProductCode 0x1D,
  GoToConfig 0x30, MTData2 0x36, Error 0x42 (code 0x21 "invalid parameter"),
  SetOutputConfiguration 0xC0; XDIs PacketCounter 0x1020, SampleTimeFine 0x1060,
  Acceleration 0x4020, RateOfTurn 0x8020, MagneticField 0xC020, float32 big-endian.
* **MTData2 packets** are assembled here item by item from the document's definition of an
  MTData2 item (``XDI u16 big-endian | size u8 | payload``, float32 big-endian vectors), with
  values of our own choosing, in the order and with the extra outputs (DeltaV, DeltaQ,
  FreeAcceleration, Quaternion, StatusWord) an MTi-300 configured by MT Manager sends; and a
  SetOutputConfiguration message as MT Manager writes one (``XDI u16 | rate u16`` pairs).

The frames are assembled here with :func:`xbus_frame`, written from the document's rule (not
with magcal's encoder), and the expected numbers are the values packed into them.
"""

import struct

import numpy as np
import pytest

from magcal.device import xbus
from magcal.device.handshake import ConnectOptions, run_handshake
from magcal.device.protocols import make_decoder
from magcal.errors import DeviceError, InputError


def xbus_frame(mid: int, data: bytes) -> bytes:
    """A message as the MT Low-Level document defines it (independent of magcal.xbus)."""
    if len(data) < 0xFF:
        length = bytes([len(data)])
    else:
        length = bytes([0xFF, len(data) >> 8, len(data) & 0xFF])
    body = bytes([0xFF, mid]) + length + data
    return b"\xfa" + body + bytes([(256 - sum(body) % 256) % 256])


def item(xdi: int, payload: bytes) -> bytes:
    return struct.pack(">HB", xdi, len(payload)) + payload


def vector(xdi: int, values) -> bytes:
    return item(xdi, struct.pack(f">{len(values)}f", *values))


def mtdata2(values: dict, counter: int = 42581, ticks: int = 5719854,
            inertial: bool = True) -> bytes:
    """An MTi-300's MTData2 payload: counter, time, quaternion, and (``inertial``) delta v,
    acceleration, free acceleration, rate of turn, delta q, the field where ``values`` has
    one, and the status word."""
    out = item(0x1020, struct.pack(">H", counter)) + item(0x1060, struct.pack(">I", ticks))
    out += vector(0x2010, (0.9980, -0.0088, 0.0049, -0.0622))
    if inertial:
        out += vector(0x4010, (-0.0002, -0.0004, 0.0246))
        out += vector(0x4020, values["acc"])
        out += vector(0x4030, (0.0080, 0.0111, 0.0267))
        out += vector(0x8020, values["gyr"])
        out += vector(0x8030, (1.0, -0.0000068, -0.0000057, 0.0000099))
        if "mag" in values:
            out += vector(0xC020, values["mag"])
    return out + item(0xE020, struct.pack(">I", 0x00400003))


def as_float32(values: dict) -> dict:
    """The values as the float32 cells carry them."""
    return {k: tuple(np.float32(v) for v in vs) if isinstance(vs, tuple) else vs
            for k, vs in values.items()}


VALUES_1 = as_float32({"counter": 42581, "ticks": 5719854,
                       "acc": (-0.07915300, -0.16655955, 9.82217598),
                       "gyr": (-0.00541657, -0.00458360, 0.00792891),
                       "mag": (-0.30001938, 1.42270923, 0.58756894)})
VALUES_2 = as_float32({"counter": 42577, "ticks": 5719754,
                       "acc": (-0.07548456, -0.16306208, 9.79367447),
                       "gyr": (-0.00366867, -0.00592768, -0.00648797),
                       "mag": (-0.28488919, 1.42517734, 0.59548044)})
VALUES_3 = as_float32({"acc": (-0.10789835, -0.18410529, 9.81525326),
                       "gyr": (-0.00086874, -0.00810772, -0.00362992)})  # no field
PACKET_1 = mtdata2(VALUES_1)
PACKET_2 = mtdata2(VALUES_2, counter=42577, ticks=5719754)
PACKET_3 = mtdata2(VALUES_3, counter=36240, ticks=5561329)
PACKET_NO_INERTIAL = mtdata2({}, counter=18050, ticks=29686846, inertial=False)
# SetOutputConfiguration as MT Manager writes it: PacketCounter and SampleTimeFine in every
# packet (rate 0xFFFF), quaternion, acceleration, delta v, free acceleration, rate of turn,
# delta q at 400 Hz, MagneticField at 100 Hz, temperature 10 Hz, pressure 50 Hz, status word.
MT_MANAGER_OUTPUT_CONFIGURATION = xbus_frame(0xC0, b"".join(
    struct.pack(">HH", xdi, rate) for xdi, rate in (
        (0x1020, 0xFFFF), (0x1060, 0xFFFF), (0x2010, 400), (0x4020, 400), (0x4010, 400),
        (0x4030, 400), (0x8020, 400), (0x8030, 400), (0xC020, 100), (0x0810, 10),
        (0x3010, 50), (0xE020, 0xFFFF))))


def decode(data: bytes, chunk: int | None = None):
    decoder = make_decoder("xsens-mtdata2")
    if chunk is None:
        return decoder.feed(data), decoder
    rows = [decoder.feed(data[i:i + chunk]) for i in range(0, len(data), chunk)]
    return np.vstack(rows), decoder


def stamped(payload: bytes, counter: int, ticks: int) -> bytes:
    """A packet with its PacketCounter and SampleTimeFine (its first 12 bytes) set."""
    stamps = bytes.fromhex("10 20 02") + struct.pack(">H", counter) + \
        bytes.fromhex("10 60 04") + struct.pack(">I", ticks)
    return xbus_frame(0x36, stamps + payload[12:])


def row_of(values: dict) -> np.ndarray:
    return np.array([*values["gyr"], *values["acc"], *values.get("mag", [np.nan] * 3)])


# -- framing --------------------------------------------------------------------------------
@pytest.mark.parametrize("mid, documented", [
    (0x30, "FA FF 30 00 D1"),  # GoToConfig
    (0x10, "FA FF 10 00 F1"),  # GoToMeasurement
    (0x00, "FA FF 00 00 01"),  # ReqDID
    (0x31, "FA FF 31 00 D0"),  # GoToConfigAck
])
def test_messages_are_the_documented_bytes(mid, documented):
    assert xbus.message(mid) == bytes.fromhex(documented) == xbus_frame(mid, b"")


def test_a_documented_long_message_checks_and_splits():
    found, rest = xbus.messages(MT_MANAGER_OUTPUT_CONFIGURATION)
    assert rest == len(MT_MANAGER_OUTPUT_CONFIGURATION)
    assert [(mid, len(data)) for mid, data, _, _ in found] == [(0xC0, 0x30)]
    # Our configuration asks for the same entries as MT Manager's (400 Hz, field 100 Hz).
    ours = xbus.output_configuration(400, 100)
    pairs = {ours[i:i + 4] for i in range(0, len(ours), 4)}
    theirs = MT_MANAGER_OUTPUT_CONFIGURATION[4:-1]
    assert pairs <= {theirs[i:i + 4] for i in range(0, len(theirs), 4)}
    assert len(pairs) == 5


# -- MTData2 decoding -----------------------------------------------------------------------
def test_an_mti_packet_decodes_to_its_values():
    rows, decoder = decode(xbus_frame(0x36, PACKET_1))
    assert rows.shape == (1, 10) and decoder.stats.frames == 1
    np.testing.assert_allclose(rows[0, 1:], row_of(VALUES_1), rtol=2e-7, atol=1e-8)
    assert rows[0, 0] == 0.0  # first sample at 0
    assert decoder.stats.malformed == decoder.stats.crc_errors == decoder.stats.skipped_bytes == 0


def test_packet_counter_gap_and_sample_time_fine():
    """Packet 2 then packet 1: PacketCounter 42577 -> 42581 (3 packets missing) and
    SampleTimeFine 5719754 -> 5719854 ticks of 10 kHz (10 ms: a 400 Hz unit)."""
    rows, decoder = decode(xbus_frame(0x36, PACKET_2) + xbus_frame(0x36, PACKET_1))
    assert len(rows) == 2 and decoder.stats.dropped == 3
    np.testing.assert_allclose(rows[:, 0], [0.0, (5719854 - 5719754) / 10_000], atol=1e-12)
    np.testing.assert_allclose(rows[0, 1:], row_of(VALUES_2), rtol=2e-7, atol=1e-8)


def test_a_packet_without_magnetic_field_is_a_row_with_nan_field():
    rows, decoder = decode(xbus_frame(0x36, PACKET_3))
    assert len(rows) == 1 and np.isnan(rows[0, 7:]).all()
    np.testing.assert_allclose(rows[0, 1:7], row_of(VALUES_3)[:6], rtol=2e-7, atol=1e-8)


def test_a_packet_without_inertial_data_gives_no_row_and_no_gap():
    """A packet without Acceleration/RateOfTurn: its counter still counts."""
    data = (stamped(PACKET_1, 100, 1000) + stamped(PACKET_NO_INERTIAL, 101, 1025)
            + stamped(PACKET_1, 102, 1050))
    rows, decoder = decode(data)
    assert len(rows) == 2 and decoder.stats.dropped == 0 and decoder.stats.ignored == 1
    np.testing.assert_allclose(rows[:, 0], [0.0, 0.005], atol=1e-12)


def test_bad_checksum_is_counted_and_the_next_packet_kept():
    bad = bytearray(xbus_frame(0x36, PACKET_2))
    bad[-1] ^= 0x01
    rows, decoder = decode(bytes(bad) + xbus_frame(0x36, PACKET_1))
    assert len(rows) == 1 and decoder.stats.crc_errors == 1
    # The damaged packet is lost too: from the counter's point of view a gap, but the first
    # good packet has nothing before it to compare with.
    np.testing.assert_allclose(rows[0, 1:], row_of(VALUES_1), rtol=2e-7, atol=1e-8)


def test_extended_length_and_unknown_outputs_are_skipped():
    """A payload over 254 bytes (LEN FF, 2-byte length): packet 1 plus unknown outputs
    (Temperature 0x0810 and twenty Quaternion-sized items of an unused XDI)."""
    extra = bytes.fromhex("08 10 04 42 16 80 00") + b"".join(
        bytes.fromhex("20 10 10") + bytes(16) for _ in range(20))
    payload = PACKET_1 + extra
    frame = xbus_frame(0x36, payload)
    assert len(payload) > 254 and frame[3] == 0xFF
    rows, decoder = decode(frame, chunk=7)
    assert len(rows) == 1 and decoder.stats.malformed == 0
    np.testing.assert_allclose(rows[0, 1:], row_of(VALUES_1), rtol=2e-7, atol=1e-8)


def test_counter_and_time_wrap_around():
    """PacketCounter wraps at 65536, SampleTimeFine at 2^32 (both unsigned, big-endian)."""
    counters = [65533, 65534, 65535, 0, 2]            # one missing across the wrap
    ticks = [(2**32 - 75 + 25 * k) % 2**32 for k in (0, 1, 2, 3, 5)]
    data = b"".join(stamped(PACKET_1, c, t) for c, t in zip(counters, ticks, strict=True))
    rows, decoder = decode(data, chunk=3)
    assert len(rows) == 5 and decoder.stats.dropped == 1
    np.testing.assert_allclose(rows[:, 0], np.array([0, 1, 2, 3, 5]) * 25 / 10_000, atol=1e-12)


def test_the_decoder_tells_the_rates_of_a_unit_it_did_not_configure():
    """400 Hz packets (25 ticks apart), MagneticField in every fourth (packet 1 with it,
    packet 3 without), one packet lost on the way."""
    data = b"".join(stamped(PACKET_1 if k % 4 == 0 else PACKET_3, 7 + k, 5000 + 25 * k)
                    for k in range(30) if k != 9)
    rows, decoder = decode(data, chunk=50)
    assert len(rows) == 29 and decoder.stats.dropped == 1
    assert decoder.device_info == {"rate_hz": "400", "mag_rate_hz": "100"}
    np.testing.assert_array_equal(np.isfinite(rows[:, 7:]).all(1),
                                  [k % 4 == 0 for k in range(30) if k != 9])


def test_repeated_packet_is_malformed():
    frame = xbus_frame(0x36, PACKET_1)
    rows, decoder = decode(frame + frame)
    assert len(rows) == 1 and decoder.stats.malformed == 1 and decoder.stats.dropped == 0


def test_noise_never_raises_and_every_packet_after_it_is_read():
    noise = np.random.default_rng(4).integers(0, 256, 100_000, dtype=np.uint8).tobytes()
    rows, decoder = decode(noise + xbus_frame(0x36, PACKET_2) + xbus_frame(0x36, PACKET_1),
                           chunk=4096)
    assert len(rows) >= 2
    np.testing.assert_allclose(rows[-1, 1:], row_of(VALUES_1), rtol=2e-7, atol=1e-8)


def test_device_id_and_product_code_in_the_stream_are_kept():
    data = xbus_frame(0x01, bytes.fromhex("037003F8")) + xbus_frame(0x1D, b"MTi-300-2A5G4")
    rows, decoder = decode(data)
    assert len(rows) == 0 and decoder.device_info == {"unit_id": "037003F8",
                                                      "model": "MTi-300-2A5G4"}


# -- the handshake and the emulated device --------------------------------------------------
def test_handshake_sends_the_documented_commands_and_reads_the_metadata():
    device = xbus.MtiDevice(100, seed=7)
    sent, inbox = [], bytearray()

    def write(data):
        sent.append(bytes(data))
        inbox.extend(device.receive(data))

    def read():
        out = bytes(inbox)
        inbox.clear()
        return out
    meta, rest = run_handshake(xbus.handshake(ConnectOptions(rate_hz=400)), write, read)
    assert sent[:3] == [bytes.fromhex("FA FF 30 00 D1"), bytes.fromhex("FA FF 00 00 01"),
                        xbus_frame(0x1C, b"")]
    assert sent[3] == xbus_frame(0xC0, bytes.fromhex(
        "10 20 FF FF 10 60 FF FF 40 20 01 90 80 20 01 90 C0 20 00 64"))
    assert sent[4] == bytes.fromhex("FA FF 10 00 F1")
    assert meta["unit_id"] == "03880007" and meta["model"] == "MTi-630-8A1G6"
    assert (meta["rate_hz"], meta["mag_rate_hz"], meta["mag_unit"]) == ("400", "100", "a.u.")
    assert device.streaming and device.rate_hz == 400 and device.mag_rate_hz == 100


def test_emulated_device_answers_as_documented():
    device = xbus.MtiDevice(100, streaming=True)
    assert device.receive(bytes.fromhex("FA FF 30 00 D1")) == bytes.fromhex("FA FF 31 00 D0")
    assert device.receive(MT_MANAGER_OUTPUT_CONFIGURATION) == xbus_frame(
        0xC1, MT_MANAGER_OUTPUT_CONFIGURATION[4:-1])  # the ack echoes the configuration
    assert device.rate_hz == 400 and device.mag_rate_hz == 100
    assert device.receive(bytes.fromhex("FA FF 10 00")) == b""  # incomplete: waits
    assert device.receive(bytes.fromhex("F1")) == xbus_frame(0x11, b"")  # GoToMeasurementAck
    assert device.receive(MT_MANAGER_OUTPUT_CONFIGURATION) == xbus_frame(0x42, b"\x04")


def test_emulated_frames_decode_with_the_field_where_it_was_sent():
    device = xbus.MtiDevice(400)
    n = 12
    mag = np.tile([0.3, -1.2, 0.5], (n, 1))
    mag[np.arange(n) % 4 != 0] = np.nan
    gyr, acc = np.full((n, 3), 0.01), np.tile([0.0, 0.0, 9.81], (n, 1))
    frames = device.frames(np.arange(n) / 400, gyr, acc, mag)
    assert all(f[:3] == b"\xfa\xff\x36" for f in frames)
    rows, decoder = decode(b"".join(frames))
    assert len(rows) == n and decoder.stats.dropped == 0
    np.testing.assert_array_equal(np.isfinite(rows[:, 7:]).all(1), np.arange(n) % 4 == 0)
    np.testing.assert_allclose(rows[:, 0], np.arange(n) / 400, atol=1e-12)


def test_a_refusal_is_a_device_error():
    error = xbus_frame(0x42, b"\x21")  # Error, "invalid parameter"
    with pytest.raises(DeviceError, match="invalid parameter"):
        xbus.expect_reply(0xC1, "SetOutputConfiguration")(error)


@pytest.mark.parametrize("rate", [0, 150, 399.5, 800])
def test_rates_the_mti_cannot_output_are_refused_before_connecting(rate):
    with pytest.raises(InputError, match="divisor of 400"):
        next(xbus.handshake(ConnectOptions(rate_hz=rate)))


@pytest.mark.parametrize("rate, field", [(400, 100), (200, 100), (100, 100), (50, 50),
                                         (80, 80)])
def test_field_rate_is_the_highest_up_to_100_hz_dividing_the_rate(rate, field):
    assert xbus.output_rates(rate) == (rate, field)
