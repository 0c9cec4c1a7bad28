"""Xsens / Movella MTi over serial: Xbus messages, MTData2 data (protocol ``xsens-mtdata2``).

CONTRACTS.md section 5.4. A message is ``FA | BID FF | MID | LEN | DATA | CHECKSUM``; ``LEN``
0xFF means a 2-byte big-endian extended length follows; the checksum makes the sum of every
byte after ``FA`` zero modulo 256. A command with MID ``m`` is acknowledged with ``m + 1``;
an Error message (0x42, one code byte) refuses it.

Connect (:func:`handshake`): GoToConfig, ReqDID and ReqProductCode (the recording's
``unit_id`` as 8 hex digits and ``model``), SetOutputConfiguration (PacketCounter and
SampleTimeFine with every packet, Acceleration and RateOfTurn at the chosen rate, MagneticField
at the highest rate up to 100 Hz that divides it), GoToMeasurement. A unit that does not answer
GoToConfig but streams (or ``configure=False``) is recorded as it is configured.

Data (:class:`XbusDecoder`): MTData2 (0x36), repeated ``{XDI u16 BE, size u8, payload}``;
PacketCounter (0x1020), SampleTimeFine (0x1060, 10 kHz ticks, unwrapped over 32 bits),
Acceleration (0x4020, m/s^2), RateOfTurn (0x8020, rad/s), MagneticField (0xC020, a.u.) as
float32 (or float64: XDI low nibble 3) big-endian; other outputs are skipped. A packet without
MagneticField gives a row with NaN field; PacketCounter gaps (wrapping at 65536) are dropped
samples, bad checksums ``crc_errors``.

:class:`MtiDevice` is the emulator's model of a unit (see :mod:`magcal.device.emulator`).
"""

from __future__ import annotations

import math
import struct

import numpy as np

from ..errors import DeviceError, InputError
from ..sensors import SensorDescription
from .handshake import ConnectOptions, Exchange, Handshake
from .protocols import Decoder

PREAMBLE, BUS_ID = 0xFA, 0xFF
EXTENDED = 0xFF        # LEN value announcing a 2-byte extended length
MAX_LENGTH = 2048      # longest DATA accepted (the MTi's own limit is 2048 bytes)

REQ_DID, DEVICE_ID = 0x00, 0x01
GO_TO_MEASUREMENT = 0x10
REQ_PRODUCT_CODE, PRODUCT_CODE = 0x1C, 0x1D
GO_TO_CONFIG = 0x30
MTDATA2 = 0x36
ERROR = 0x42
SET_OUTPUT_CONFIGURATION = 0xC0
ERROR_CODES = {0x03: "invalid period", 0x04: "invalid message", 0x1E: "timer overflow",
               0x20: "invalid baud rate", 0x21: "invalid parameter"}

PACKET_COUNTER, SAMPLE_TIME_FINE = 0x1020, 0x1060
ACCELERATION, RATE_OF_TURN, MAGNETIC_FIELD = 0x4020, 0x8020, 0xC020
EVERY_PACKET = 0xFFFF  # output frequency of counters/time stamps: with every packet
TICKS_PER_S = 10_000   # SampleTimeFine
DEFAULT_RATE_HZ = 100.0
MAX_MAG_RATE_HZ = 100.0
RATE_PACKETS = 16      # the decoder tells the rates from the first packets
BASE_RATE_HZ = 400     # MTi 600/100 series: output rates divide 400 Hz (field: 100 Hz)
PACKET_BYTES = 4 + 5 + 7 + 2 * 15 + 1  # an MTData2 packet as configured, without the field
FIELD_BYTES = 15                       # the MagneticField item
_VECTORS = {ACCELERATION: 4, RATE_OF_TURN: 1, MAGNETIC_FIELD: 7}  # row column of x
_FLOAT_FORMATS = {0x0: ">3f", 0x3: ">3d"}   # XDI precision nibble: float32, float64
_XDI_ITEM = struct.Struct(">HB")


def checksum(body: bytes) -> int:
    """The byte that makes ``sum(body) + checksum`` zero modulo 256 (``body`` from BID on)."""
    return -sum(body) & 0xFF


def message(mid: int, data: bytes = b"") -> bytes:
    """One Xbus message to or from a unit on the serial bus (BID 0xFF)."""
    n = len(data)
    length = bytes([n]) if n < EXTENDED else bytes([EXTENDED]) + n.to_bytes(2, "big")
    body = bytes([BUS_ID, mid]) + length + data
    return bytes([PREAMBLE]) + body + bytes([checksum(body)])


def split_message(buf: bytes | bytearray, pos: int) -> tuple[int, int, int, int] | None | bool:
    """The message starting at ``buf[pos]`` (an ``FA``): ``(mid, data_start, data_end, end)``,
    None when more bytes are needed, False when it cannot be a message or its checksum is
    wrong (the caller resynchronises one byte further)."""
    if len(buf) - pos < 4:
        return None if len(buf) - pos < 2 or buf[pos + 1] == BUS_ID else False
    if buf[pos + 1] != BUS_ID:
        return False
    start, length = pos + 4, buf[pos + 3]
    if length == EXTENDED:
        if len(buf) - pos < 6:
            return None
        start, length = pos + 6, int.from_bytes(buf[pos + 4:pos + 6], "big")
        if length > MAX_LENGTH:
            return False
    end = start + length + 1
    if len(buf) < end:
        return None
    if sum(memoryview(buf)[pos + 1:end]) & 0xFF:
        return False
    return buf[pos + 2], start, end - 1, end


def messages(buf: bytes) -> tuple[list[tuple[int, bytes, int, int]], int]:
    """Every complete valid message in ``buf`` as ``(mid, data, start, end)``, and the index
    where an unfinished one starts (or ``len(buf)``)."""
    found, pos = [], 0
    while (pos := buf.find(bytes([PREAMBLE]), pos)) >= 0:
        parts = split_message(buf, pos)
        if parts is None:
            return found, pos
        if parts is False:
            pos += 1
            continue
        mid, start, stop, end = parts
        found.append((mid, bytes(buf[start:stop]), pos, end))
        pos = end
    return found, len(buf)


class XbusDecoder(Decoder):
    """MTData2 packets to rows; acks and other messages are counted as ignored."""

    protocol = "xsens-mtdata2"
    has_device_time = True

    def __init__(self, sensor: SensorDescription | None = None):
        super().__init__(sensor)
        self._last_counter: int | None = None
        self._last_ticks: int | None = None
        self._elapsed_ticks = 0
        self._first_packets: list[tuple[int, bool]] = []  # (elapsed ticks, has field)

    def _decode(self) -> list[tuple]:
        buf, stats, rows, pos = self._buf, self.stats, [], 0
        while True:
            start = buf.find(b"\xfa", pos)
            if start < 0:
                stats.skipped_bytes += len(buf) - pos
                pos = len(buf)
                break
            stats.skipped_bytes += start - pos
            pos = start
            parts = split_message(buf, pos)
            if parts is None:
                break
            if parts is False:
                if _looks_like_header(buf, pos):
                    stats.crc_errors += 1
                stats.skipped_bytes += 1
                pos += 1
                continue
            mid, data_start, data_end, end = parts
            row = self._message(mid, bytes(buf[data_start:data_end]))
            if row is not None:
                rows.append(row)
            pos = end
        del buf[:pos]
        return rows

    def _message(self, mid: int, data: bytes) -> tuple | None:
        if mid == MTDATA2:
            return self._mtdata2(data)
        if mid == DEVICE_ID and len(data) == 4:
            self._add_info([(b"unit_id", data.hex().upper().encode())])
        elif mid == PRODUCT_CODE and data.strip(b"\0 "):
            self._add_info([(b"model", data.strip(b"\0 "))])
        else:
            self.stats.ignored += 1
        return None

    def _mtdata2(self, data: bytes) -> tuple | None:
        """A row, or None: for a packet that does not parse or repeats the last one
        (malformed), or one without time stamp, acceleration or rate of turn (ignored; its
        PacketCounter still counts, so it leaves no gap)."""
        items = mtdata2_items(data)
        if items is None or SAMPLE_TIME_FINE not in items:
            self.stats.malformed += items is None
            self.stats.ignored += items is not None
            return None
        if not self._advance(items.get(PACKET_COUNTER), items[SAMPLE_TIME_FINE]):
            return None
        if not {ACCELERATION, RATE_OF_TURN} <= items.keys():
            self.stats.ignored += 1
            return None
        if len(self._first_packets) < RATE_PACKETS:
            self._learn_rates(MAGNETIC_FIELD in items)
        row = [self._elapsed_ticks / TICKS_PER_S] + [math.nan] * 9
        for xdi, column in _VECTORS.items():
            if xdi in items:
                row[column:column + 3] = items[xdi]
        return tuple(row)

    def _learn_rates(self, has_field: bool) -> None:
        """``rate_hz`` and ``mag_rate_hz`` in :attr:`device_info` from the first packets'
        SampleTimeFine (what a unit recorded as it streams, unconfigured, says of itself)."""
        self._first_packets.append((self._elapsed_ticks, has_field))
        if len(self._first_packets) < RATE_PACKETS:
            return
        ticks = np.array([t for t, _ in self._first_packets])
        field = ticks[[f for _, f in self._first_packets]]
        rates = [("rate_hz", ticks)] + ([("mag_rate_hz", field)] if len(field) > 1 else [])
        self._add_info([(key.encode(), f"{TICKS_PER_S / np.median(np.diff(t)):.4g}".encode())
                        for key, t in rates])

    def _advance(self, counter: int | None, ticks: int) -> bool:
        """Count a PacketCounter gap and unwrap SampleTimeFine; False for a repeated packet."""
        if self._last_ticks is not None:
            tick = (ticks - self._last_ticks) & 0xFFFFFFFF
            step = None if counter is None or self._last_counter is None else \
                (counter - self._last_counter) & 0xFFFF
            if tick == 0 or step == 0:
                self.stats.malformed += 1
                return False
            self.stats.dropped += (step or 1) - 1
            self._elapsed_ticks += tick
        self._last_ticks, self._last_counter = ticks, counter
        return True


def _looks_like_header(buf: bytearray, pos: int) -> bool:
    """A complete message with a wrong checksum (not just a stray 0xFA): count it corrupt."""
    return len(buf) - pos >= 4 and buf[pos + 1] == BUS_ID and buf[pos + 2] == MTDATA2


def mtdata2_items(data: bytes) -> dict[int, object] | None:
    """The known outputs of an MTData2 payload by XDI (precision bits cleared for vectors), or
    None when its items do not tile it exactly."""
    items, pos = {}, 0
    while pos < len(data):
        if len(data) - pos < _XDI_ITEM.size:
            return None
        xdi, size = _XDI_ITEM.unpack_from(data, pos)
        value = data[pos + 3:pos + 3 + size]
        if len(value) != size:
            return None
        pos += 3 + size
        if xdi == PACKET_COUNTER and size == 2:
            items[xdi] = int.from_bytes(value, "big")
        elif xdi == SAMPLE_TIME_FINE and size == 4:
            items[xdi] = int.from_bytes(value, "big")
        elif (xdi & 0xFFF0) in _VECTORS and (fmt := _FLOAT_FORMATS.get(xdi & 0x3)) \
                and size == struct.calcsize(fmt):
            vector = struct.unpack(fmt, value)
            if all(math.isfinite(v) for v in vector):
                items[xdi & 0xFFF0] = vector
    return items


def mtdata2(items: list[tuple[int, bytes]]) -> bytes:
    """An MTData2 message from ``(XDI, payload)`` items."""
    data = b"".join(_XDI_ITEM.pack(xdi, len(value)) + value for xdi, value in items)
    return message(MTDATA2, data)


# -- connect ---------------------------------------------------------------------------------
def output_rates(rate_hz: float | None) -> tuple[int, int]:
    """(inertial rate, field rate) in Hz for a requested rate; InputError if the MTi cannot."""
    rate = DEFAULT_RATE_HZ if rate_hz is None else rate_hz
    if not (rate > 0 and float(rate).is_integer() and BASE_RATE_HZ % int(rate) == 0):
        divisors = [d for d in range(1, BASE_RATE_HZ + 1) if BASE_RATE_HZ % d == 0]
        raise InputError(f"--rate {rate:g} Hz: an MTi outputs at a divisor of {BASE_RATE_HZ} Hz, "
                         f"use one of {', '.join(map(str, divisors[-8:]))}")
    rate = int(rate)
    mag = next(rate // k for k in range(1, rate + 1)
               if rate % k == 0 and rate // k <= MAX_MAG_RATE_HZ)
    return rate, mag


def check_bandwidth(rate_hz: int, mag_rate_hz: int, baudrate: int | None) -> None:
    """InputError when the configured packets cannot pass at ``baudrate`` (8N1: 10 bits per
    byte): 47 bytes per packet (header, PacketCounter, SampleTimeFine, Acceleration,
    RateOfTurn, checksum) and 15 more with MagneticField."""
    need = 10 * (rate_hz * PACKET_BYTES + mag_rate_hz * FIELD_BYTES)
    if baudrate and need > baudrate:
        raise InputError(f"--rate {rate_hz:g} Hz needs {need} bit/s, more than {baudrate} baud "
                         "carry: use --baud 921600 (set the MTi to it in MT Manager, Device "
                         "Settings) or a lower --rate")


def output_configuration(rate_hz: int, mag_rate_hz: int) -> bytes:
    """SetOutputConfiguration data: ``{XDI u16, output frequency u16}`` pairs."""
    pairs = [(PACKET_COUNTER, EVERY_PACKET), (SAMPLE_TIME_FINE, EVERY_PACKET),
             (ACCELERATION, rate_hz), (RATE_OF_TURN, rate_hz), (MAGNETIC_FIELD, mag_rate_hz)]
    return b"".join(struct.pack(">HH", xdi, hz) for xdi, hz in pairs)


def expect_reply(mid: int, what: str):
    """An ``Exchange.expect`` waiting for message ``mid`` among anything else (the unit may
    still be streaming); an Error message refuses the command."""
    def expect(received: bytes) -> int | None:
        for found, data, _, end in messages(received)[0]:
            if found == mid:
                return end
            if found == ERROR:
                code = data[0] if data else -1
                raise DeviceError(f"the MTi refused {what}: error 0x{code:02X} "
                                  f"({ERROR_CODES.get(code, 'unknown error')}); a unit of "
                                  "another series may not output this rate: try --rate 100, "
                                  "or check its settings in MT Manager")
        return None
    return expect


def expect_data(received: bytes) -> int | None:
    """An ``Exchange.expect`` for a streaming unit: the start of its first MTData2 message."""
    return next((start for mid, _, start, _ in messages(received)[0] if mid == MTDATA2), None)


def reply_data(reply: bytes, mid: int) -> bytes:
    return next(data for found, data, _, _ in messages(reply)[0] if found == mid)


def handshake(options: ConnectOptions) -> Handshake:
    """Configure the unit (or listen to it): see the module docstring. Returns the metadata."""
    rate, mag_rate = output_rates(options.rate_hz)
    if options.configure:
        check_bandwidth(rate, mag_rate, options.baudrate)
        config = yield Exchange(message(GO_TO_CONFIG), expect_reply(GO_TO_CONFIG + 1,
                                "GoToConfig"), what="GoToConfig", required=False)
        if config:
            did = yield Exchange(message(REQ_DID), expect_reply(DEVICE_ID, "ReqDID"),
                                 what="ReqDID")
            code = yield Exchange(message(REQ_PRODUCT_CODE), expect_reply(
                PRODUCT_CODE, "ReqProductCode"), what="ReqProductCode")
            yield Exchange(message(SET_OUTPUT_CONFIGURATION, output_configuration(
                rate, mag_rate)), expect_reply(SET_OUTPUT_CONFIGURATION + 1,
                                               "SetOutputConfiguration"),
                what="SetOutputConfiguration")
            yield Exchange(message(GO_TO_MEASUREMENT), expect_reply(
                GO_TO_MEASUREMENT + 1, "GoToMeasurement"), what="GoToMeasurement")
            return {**_identity(did, code), "rate_hz": f"{rate:g}",
                    "mag_rate_hz": f"{mag_rate:g}", "mag_unit": "a.u.", "configured": "yes"}
    yield Exchange(b"", expect_data, timeout_s=2.0, what="MTData2 data (listening)")
    return {"mag_unit": "a.u.",
            "configured": "no: recorded as the unit was already streaming (its own rates)"}


def probe() -> Handshake:
    """Identify the unit without changing its configuration: GoToConfig, ReqDID,
    ReqProductCode, then back to measurement (the MTi's power-up state)."""
    yield Exchange(message(GO_TO_CONFIG), expect_reply(GO_TO_CONFIG + 1, "GoToConfig"),
                   what="GoToConfig")
    did = yield Exchange(message(REQ_DID), expect_reply(DEVICE_ID, "ReqDID"), what="ReqDID")
    code = yield Exchange(message(REQ_PRODUCT_CODE), expect_reply(PRODUCT_CODE,
                          "ReqProductCode"), what="ReqProductCode")
    yield Exchange(message(GO_TO_MEASUREMENT), expect_reply(GO_TO_MEASUREMENT + 1,
                   "GoToMeasurement"), what="GoToMeasurement")
    return _identity(did, code)


def _identity(did: bytes, code: bytes) -> dict[str, str]:
    return {"unit_id": reply_data(did, DEVICE_ID).hex().upper(),
            "model": reply_data(code, PRODUCT_CODE).strip(b"\0 ").decode("ascii", "replace")}


def farewell() -> bytes:
    """Nothing: the MTi is left measuring, as it was found (MT Manager does the same)."""
    return b""


# -- emulator's device model -------------------------------------------------------------------
class MtiDevice:
    """An MTi on the serial bus as the emulator serves it.

    It powers up measuring (``streaming``) at ``rate_hz`` with the field at its own rate
    (:func:`output_rates`), answers GoToConfig, ReqDID, ReqProductCode, SetOutputConfiguration
    (rates must divide 400 Hz, field 100 Hz; else Error 0x21) and GoToMeasurement with the
    MID + 1 acknowledgements; in measurement mode only GoToConfig, ReqDID and ReqProductCode
    (anything else: Error 0x04). ``answers=False``: a unit whose receive line is not connected
    (it streams and never answers). The DeviceID is drawn from ``seed``. ``baudrate`` is the
    one it is set to (921600, as for 400 Hz; a pty or socket does not enforce it);
    ``max_rate_hz`` the highest output rate it accepts (a lower one: a unit of another series).
    """

    def __init__(self, rate_hz: float | None = None, seed: int = 0, *, streaming: bool = True,
                 answers: bool = True, product_code: str = "MTi-630-8A1G6",
                 first_counter: int = 0, first_ticks: int = 0, baudrate: int = 921600,
                 max_rate_hz: int = BASE_RATE_HZ):
        self.rate_hz, self.mag_rate_hz = (float(r) for r in output_rates(rate_hz))
        self.baudrate, self.max_rate_hz = baudrate, max_rate_hz
        self.device_id = 0x03880000 + (seed & 0xFFFF)
        self.product_code = product_code
        self.streaming, self.answers = streaming, answers
        self.counter, self.ticks = first_counter, first_ticks
        self._buf = bytearray()

    @property
    def unit_id(self) -> str:
        return f"{self.device_id:08X}"

    def receive(self, data: bytes) -> bytes:
        self._buf += data
        found, unfinished = messages(bytes(self._buf))
        del self._buf[:unfinished]
        if not self.answers:
            return b""
        return b"".join(self._answer(mid, payload) for mid, payload, _, _ in found)

    def _answer(self, mid: int, data: bytes) -> bytes:
        if mid == GO_TO_CONFIG:
            self.streaming = False
            return message(mid + 1)
        if mid == REQ_DID:
            return message(DEVICE_ID, self.device_id.to_bytes(4, "big"))
        if mid == REQ_PRODUCT_CODE:
            return message(PRODUCT_CODE, self.product_code.encode())
        if self.streaming:
            return message(ERROR, bytes([0x04]))
        if mid == GO_TO_MEASUREMENT:
            self.streaming = True
            return message(mid + 1)
        if mid == SET_OUTPUT_CONFIGURATION:
            return self._configure(data)
        return message(ERROR, bytes([0x04]))

    def _configure(self, data: bytes) -> bytes:
        pairs = dict(struct.iter_unpack(">HH", data)) if len(data) % 4 == 0 else {}
        rate, mag = pairs.get(ACCELERATION), pairs.get(MAGNETIC_FIELD)
        if not (rate and rate == pairs.get(RATE_OF_TURN) and BASE_RATE_HZ % rate == 0
                and rate <= self.max_rate_hz
                and (mag is None or (mag <= MAX_MAG_RATE_HZ and rate % mag == 0))):
            return message(ERROR, bytes([0x21]))
        self.rate_hz, self.mag_rate_hz = float(rate), float(mag or 0)
        return message(SET_OUTPUT_CONFIGURATION + 1, data)

    def frames(self, time_s, gyr, acc, mag) -> list[bytes]:
        """One MTData2 message per sample; no MagneticField where ``mag`` is NaN."""
        out, step = [], round(TICKS_PER_S / self.rate_hz)
        for g, a, m in zip(np.atleast_2d(gyr), np.atleast_2d(acc), np.atleast_2d(mag),
                           strict=True):
            items = [(PACKET_COUNTER, struct.pack(">H", self.counter & 0xFFFF)),
                     (SAMPLE_TIME_FINE, struct.pack(">I", self.ticks & 0xFFFFFFFF)),
                     (ACCELERATION, struct.pack(">3f", *a)), (RATE_OF_TURN, struct.pack(">3f", *g))]
            if np.isfinite(m).all():
                items.append((MAGNETIC_FIELD, struct.pack(">3f", *m)))
            out.append(mtdata2(items))
            self.counter += 1
            self.ticks += step
        return out

    @staticmethod
    def corrupt(frame: bytes) -> bytes:
        """A damaged copy whose checksum no longer matches."""
        return frame[:-1] + bytes([frame[-1] ^ 0x5A])
