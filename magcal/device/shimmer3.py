"""Shimmer3 running LogAndStream firmware (CONTRACTS 5.5): handshake, decoder, device model.

Written from the public ShimmerResearch firmware sources (``shimmer3``: ``LogAndStream/
shimmer_btsd.h``, ``shimmer3_common_source/Bluetooth_SD/shimmer_bt_comms.h``, ``main.c``;
``log-and-stream-common``: ``Calibration/shimmer_calibration.{h,c}`` and the protocol and
streaming-format documents under ``docs/``). The GPL-licensed Python client is not used.

The protocol is an unframed byte stream over Bluetooth SPP (the dock's serial port speaks
another, configuration-only protocol). The host sends a command byte and its arguments; the
unit answers ``ACK`` (0xFF), for a query followed by a response opcode and its payload, or
``NACK`` (0xFE) when it refuses (a configuration write while it is logging to its card); it
ignores bytes it does not know. Once streaming, each sample is a data packet ``0x00 |
timestamp (3 bytes, little-endian, 32768 Hz ticks) | channels``, with no length and no
checksum: what the channel bytes mean comes only from the inquiry response's channel list,
and replies to commands sent while streaming sit between packets.

**Handshake** (:func:`handshake`): stop streaming (a unit left streaming by a previous
session), device version (must be a Shimmer3), firmware version (must be LogAndStream), the
unit's name (its ``unit_id``), then, with ``configure``, the sampling rate (32768 Hz divided by
an integer) and the sensors (low-noise accelerometer, gyroscope, magnetometer); the inquiry
(rate, configuration bytes, channel list) and the unit's own accelerometer and gyroscope
calibration give the recording's metadata. The last write repeats the inquiry and the two
calibration queries and starts streaming in one go: their answers arrive in the stream the
decoder reads, which is how the decoder learns the packet layout and the scaling (it reads
everything it needs from the bytes, like any other decoder).

**Decoder** (:class:`Shimmer3Decoder`): channels by id, never by position; each channel's byte
order as the board sends it (gyroscope big-endian; magnetometer big-endian on the LSM303DLHC,
whose axes come X, Z, Y, little-endian on the later LSM303AHTR, X, Y, Z: the inquiry's axis
order tells them apart); time from the timestamp, unwrapped, first sample at 0; a timestamp
step of ``k`` periods counts ``k - 1`` dropped samples. As packets carry no checksum, a packet
is accepted only when its timestamp lies on the sampling grid after the last one and the
next packet starts on the grid right after it (a reply may sit between them; noise may too,
then two packets in a row must follow it); a packet that lost bytes shows by a whole packet
starting inside it. The first packet, and one far from the last (a long gap, or noise that
looks like a packet), need three packets in a row. The decoder so holds the last packet
until the next bytes arrive (:meth:`Shimmer3Decoder.finish` returns it at the end of the
stream). A packet that lost bytes right before noise cannot be told from a whole one.
Anything else is a corrupt region, counted once in ``malformed`` and resynchronised.
Gyroscope (rad/s) and accelerometer (m/s^2) are scaled by the unit's calibration
``c = R^-1 K^-1 (u - b)``, or, where it cannot be read (all 0xFF, degenerate), by the
firmware's documented defaults for the configured range; the magnetometer stays in raw
counts, repeated values included (the chip converts more slowly than the unit samples at
high rates, and the firmware resends its last reading).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Generator
from dataclasses import dataclass

import numpy as np

from ..errors import DeviceError, InputError
from ..sensors import SensorDescription, load_sensor
from .handshake import ConnectOptions, Exchange
from .protocols import ROW_WIDTH, Decoder

# Packet types and commands (shimmer_bt_comms.h).
DATA_PACKET = 0x00
INQUIRY = 0x01
INQUIRY_RESPONSE = 0x02
SET_SAMPLING_RATE = 0x05
START_STREAMING = 0x07
SET_SENSORS = 0x08
LN_ACCEL_CALIBRATION_RESPONSE = 0x12
GET_LN_ACCEL_CALIBRATION = 0x13
GYRO_CALIBRATION_RESPONSE = 0x15
GET_GYRO_CALIBRATION = 0x16
STOP_STREAMING = 0x20
DEVICE_VERSION_RESPONSE = 0x25
GET_FW_VERSION = 0x2E
FW_VERSION_RESPONSE = 0x2F
GET_DEVICE_VERSION = 0x3F
SHIMMERNAME_RESPONSE = 0x7A
GET_SHIMMERNAME = 0x7B
INSTREAM_CMD_RESPONSE = 0x8A
STATUS_RESPONSE = 0x71
NACK = 0xFE
ACK = 0xFF

CLOCK_HZ = 32768            # the timestamp's and the sampling timer's clock
TIMESTAMP_BYTES = 3
DEFAULT_RATE_HZ = 102.4     # divider 320
HW_SHIMMER3 = 3             # DEVICE_VERSION_RESPONSE (10: Shimmer3R)
FW_LOGANDSTREAM = 3         # FW_VERSION_RESPONSE identifier (1: BtStream, 2: SDLog)
THREE_BYTE_TIMESTAMP_FROM = (0, 5, 4)  # older LogAndStream sends a 2-byte timestamp
# SET_SENSORS arguments (SENSORS0..2, shimmer_btsd.h): low-noise (analog) accelerometer 0x80,
# MPU9x50 gyroscope 0x40, LSM303 magnetometer 0x20.
SENSORS = (0x80 | 0x40 | 0x20, 0x00, 0x00)
CALIBRATION_LEN = 21        # SC_DATA_LEN_STD_IMU_CALIB
GRID_TOLERANCE_TICKS = 3    # a late sample interrupt moves a stamp by a tick or two
SEARCH_BYTES = 256          # how far past a packet the next one is looked for
NEAR_PERIODS = 16           # a packet this close after another confirms it
CHAIN = 3                   # packets in a row that confirm a first or far-off packet
DEPTH = 3                   # damaged packets in a row that the decoder sees through
REPLY_STARTS = (ACK, NACK, 0x8A)  # bytes that start a reply between packets

# Channel ids (shimmer_btsd.h) and their widths in bytes on Shimmer3 (the streaming-format
# document's registry): every id a Shimmer3 may list, so that any channel set can be skipped.
LN_ACCEL = (0x00, 0x01, 0x02)   # X/Y/Z_A_ACCEL: 12-bit ADC, uint16 little-endian
MAG = (0x07, 0x08, 0x09)        # X/Y/Z_MAG: LSM303
GYRO = (0x0A, 0x0B, 0x0C)       # X/Y/Z_GYRO: MPU9x50, int16 big-endian
WIDTHS = {**{cid: 2 for cid in range(0x00, 0x1B)}, 0x1B: 3, 0x1C: 2, 0x1D: 1, 0x1E: 3,
          0x1F: 3, 0x20: 1, 0x21: 3, 0x22: 3, 0x23: 2, 0x24: 2, 0x25: 2, 0x26: 2, 0x27: 2,
          0x28: 2}
MAX_CHANNELS = 45
MAX_NAME = 64               # the longest name or directory a reply carries

GYRO_SENSITIVITY = (131.0, 65.5, 32.8, 16.4)  # LSB per deg/s for +-250/500/1000/2000 deg/s
GYRO_RANGES_DPS = (250, 500, 1000, 2000)
# LSM303DLHC magnetometer output rates by config byte 2 bits 4-2 (LSM303DLHC_MAG_*HZ).
LSM303DLHC_MAG_RATES_HZ = (0.75, 1.5, 3.0, 7.5, 15.0, 30.0, 75.0, 220.0)
# The firmware's default alignment for the analog accelerometer and the gyroscope.
DEFAULT_ALIGNMENT = ((0, -1, 0), (-1, 0, 0), (0, 0, -1))

Handshake = Generator[Exchange, bytes, dict[str, str]]


# -- calibration ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Calibration:
    """The kinematic model ``c = R^-1 K^-1 (u - b)`` of one sensor: ``offset`` b (counts),
    ``sensitivity`` K (counts per deg/s or per m/s^2), ``alignment`` R (3x3, rows)."""

    offset: tuple[float, float, float]
    sensitivity: tuple[float, float, float]
    alignment: tuple[tuple[float, ...], ...]
    source: str = "defaults"  # "unit": read from the unit

    def matrix(self) -> np.ndarray:
        """``R^-1 K^-1``: counts minus offset to physical units."""
        return np.linalg.inv(np.asarray(self.alignment, float)) @ np.diag(
            1.0 / np.asarray(self.sensitivity, float))

    def describe(self) -> str:
        """One metadata value: source, offset, sensitivity and alignment (rows)."""
        def numbers(values) -> str:
            return ",".join(f"{float(v):g}" for v in values)
        return (f"{self.source}: offset={numbers(self.offset)} sensitivity="
                f"{numbers(self.sensitivity)} alignment="
                f"{numbers(np.ravel(self.alignment))}")


def parse_calibration(block: bytes, *, gyro: bool) -> Calibration | None:
    """A 21-byte calibration block (SC_DATA_LEN_STD_IMU_CALIB: offsets and sensitivities
    int16 big-endian, nine alignment int8 in hundredths, rows), or None where it cannot serve:
    never written (all 0xFF, as RESET_CALIBRATION_VALUE leaves it), a zero sensitivity or a
    singular alignment. The gyroscope's sensitivity is stored x100."""
    if len(block) != CALIBRATION_LEN or block == b"\xff" * CALIBRATION_LEN:
        return None
    values = struct.unpack(">3h3h9b", block)
    sensitivity = np.asarray(values[3:6], float) / (100.0 if gyro else 1.0)
    alignment = np.asarray(values[6:], float).reshape(3, 3) / 100.0
    if np.any(sensitivity <= 0) or abs(np.linalg.det(alignment)) < 0.1:
        return None
    return Calibration(tuple(float(v) for v in values[:3]), tuple(sensitivity.tolist()),
                       tuple(map(tuple, alignment.tolist())), "unit")


def default_accel_calibration() -> Calibration:
    """The analog (Kionix) accelerometer's defaults (ShimCalib_setDefaultKionixCalib)."""
    return Calibration((2047.0,) * 3, (83.0,) * 3, DEFAULT_ALIGNMENT)


def default_gyro_calibration(gyro_range: int) -> Calibration:
    """The MPU9x50 gyroscope's defaults for its range code (0..3: +-250..2000 deg/s)."""
    return Calibration((0.0,) * 3, (GYRO_SENSITIVITY[gyro_range & 3],) * 3, DEFAULT_ALIGNMENT)


def calibration_block(cal: Calibration, *, gyro: bool) -> bytes:
    """The 21-byte block a unit stores for ``cal`` (the device model's reply)."""
    scale = 100.0 if gyro else 1.0
    return struct.pack(">3h3h9b", *(round(v) for v in cal.offset),
                       *(round(v * scale) for v in cal.sensitivity),
                       *(round(100 * v) for v in np.ravel(cal.alignment)))


# -- packet layout -------------------------------------------------------------------------
@dataclass(frozen=True)
class Inquiry:
    """What an inquiry response says: sampling divider, the four configuration bytes, the
    channel ids in packet order."""

    divider: int
    config: bytes
    channels: tuple[int, ...]

    @property
    def rate_hz(self) -> float:
        return CLOCK_HZ / self.divider

    @property
    def gyro_range(self) -> int:
        return self.config[2] & 0x03          # config byte 2 bits 1-0 (MPU9150_GYRO_RANGE)

    @property
    def mag_chip(self) -> str:
        """LSM303DLHC sends its axes X, Z, Y (big-endian); the LSM303AHTR X, Y, Z."""
        return "LSM303DLHC" if self.channels.index(MAG[2]) < self.channels.index(MAG[1]) \
            else "LSM303AHTR"

    @property
    def mag_chip_rate_hz(self) -> float | None:
        """The magnetometer chip's own output rate, where the configuration says it."""
        if self.mag_chip != "LSM303DLHC":
            return None
        return LSM303DLHC_MAG_RATES_HZ[(self.config[2] >> 2) & 0x07]


def parse_inquiry(payload: bytes) -> Inquiry | None:
    """The payload after ``ACK 0x02`` (8 fixed bytes, then the channel ids); None unless it is
    a well-formed Shimmer3 inquiry response listing only known channel ids."""
    if len(payload) < 8:
        return None
    divider, config, count, buffer_size = payload[0] | payload[1] << 8, payload[2:6], \
        payload[6], payload[7]
    channels = tuple(payload[8:8 + count])
    if not (divider and 1 <= count <= MAX_CHANNELS and buffer_size == 1
            and len(channels) == count and len(set(channels)) == count
            and all(c in WIDTHS for c in channels)):
        return None
    return Inquiry(divider, bytes(config), channels)


class Layout:
    """Where each recorded value sits in a data packet, and how to read and scale it."""

    def __init__(self, inquiry: Inquiry, accel: Calibration, gyro: Calibration):
        self.inquiry = inquiry
        offsets, at = {}, 1 + TIMESTAMP_BYTES
        for cid in inquiry.channels:
            offsets[cid] = at
            at += WIDTHS[cid]
        self.length = at
        self.offsets = offsets
        mag = "<h" if inquiry.mag_chip == "LSM303AHTR" else ">h"
        self.fields = [(offsets[c], "<H") for c in LN_ACCEL] + [(offsets[c], ">h") for c in GYRO] \
            + [(offsets[c], mag) for c in MAG]
        self.accel, self.gyro = accel, gyro
        self._accel = accel.matrix()
        self._gyro = gyro.matrix() * math.radians(1.0)  # deg/s -> rad/s

    def values(self, packet: bytes) -> list[int]:
        """The nine raw counts: accelerometer, gyroscope, magnetometer (x, y, z)."""
        return [struct.unpack_from(fmt, packet, at)[0] for at, fmt in self.fields]

    def scale(self, raw: np.ndarray) -> np.ndarray:
        """Raw rows (acc, gyr, mag counts) to recording columns (gyr rad/s, acc m/s^2, mag)."""
        acc = (raw[:, 0:3] - self.accel.offset) @ self._accel.T
        gyr = (raw[:, 3:6] - self.gyro.offset) @ self._gyro.T
        return np.hstack([gyr, acc, raw[:, 6:9]])


# -- replies -------------------------------------------------------------------------------
def reply_length(buf: bytes | bytearray, pos: int = 0) -> int | None:
    """The length of the reply starting at ``buf[pos]`` (0 when it is none: not a reply, or a
    malformed one), or None while more bytes are needed to tell."""
    def need(n: int) -> int | None:
        return n if len(buf) - pos >= n else None
    first = buf[pos]
    if first == NACK:
        return 1
    if first == INSTREAM_CMD_RESPONSE:   # an unsolicited status push without its ACK prefix
        return _instream_length(buf, pos)
    if first != ACK:
        return 0
    if len(buf) - pos < 2:
        return None
    opcode = buf[pos + 1]
    if opcode == INQUIRY_RESPONSE:
        if len(buf) - pos < 10:
            return None
        total = 10 + buf[pos + 8]
        if need(total) is None:
            return None
        return total if parse_inquiry(bytes(buf[pos + 2:pos + total])) else 0
    fixed = {LN_ACCEL_CALIBRATION_RESPONSE: 2 + CALIBRATION_LEN,
             GYRO_CALIBRATION_RESPONSE: 2 + CALIBRATION_LEN, DEVICE_VERSION_RESPONSE: 3,
             FW_VERSION_RESPONSE: 8}
    if opcode in fixed:
        return need(fixed[opcode])
    if opcode == SHIMMERNAME_RESPONSE:
        if len(buf) - pos < 3:
            return None
        return need(3 + buf[pos + 2]) if buf[pos + 2] <= MAX_NAME else 0
    if opcode == INSTREAM_CMD_RESPONSE:
        inner = _instream_length(buf, pos + 1)
        return inner and inner + 1
    return 1  # a bare ACK: what follows is the next packet or reply


def _instream_length(buf, pos: int) -> int | None:
    """``0x8A`` + nested opcode + payload: status (1 byte), battery (3), SD directory (len)."""
    if len(buf) - pos < 2:
        return None
    nested = buf[pos + 1]
    if nested == STATUS_RESPONSE:
        total = 3
    elif nested == 0x94:
        total = 5
    elif nested == 0x88:  # the SD card's directory name
        if len(buf) - pos < 3:
            return None
        total = 3 + buf[pos + 2] if buf[pos + 2] <= MAX_NAME else 0
    else:
        return 0
    return total if len(buf) - pos >= total else None


# -- decoder -------------------------------------------------------------------------------
class Shimmer3Decoder(Decoder):
    """Data packets decoded by the channel list of the inquiry response found in the stream
    (see the module docstring); the calibration replies before the first packet scale it."""

    protocol = "shimmer3"
    has_device_time = True

    def __init__(self, sensor: SensorDescription | None = None):
        super().__init__(sensor or load_sensor("shimmer3"))
        self.layout: Layout | None = None
        self._inquiry: Inquiry | None = None
        self._accel_block: bytes | None = None
        self._gyro_block: bytes | None = None
        self._last_ticks: int | None = None  # raw timestamp of the last accepted packet
        self._elapsed = 0                    # ticks since the first packet
        self._synced = False                 # the last packet was accepted where it ended
        self._in_corrupt_region = False
        self._final = False                  # finish(): the stream's end confirms its last packet

    # -- stream parsing ---------------------------------------------------------------------
    def _decode(self) -> np.ndarray:
        buf, raw, pos = self._buf, [], 0
        while pos < len(buf):
            step = self._packet(buf, pos, raw) if buf[pos] == DATA_PACKET else \
                self._reply(buf, pos)
            if step is None:     # more bytes needed
                break
            if step:
                pos += step
                continue
            self._skip()
            pos += 1
        del buf[:pos]
        return self._rows(raw)

    def _reply(self, buf: bytearray, pos: int) -> int | None:
        """A reply between packets (what follows it must start a packet or a reply)."""
        whole = self._reply_then_packet(buf, pos)
        if not whole:
            return None if whole is None else 0
        length = reply_length(buf, pos)
        self._take_reply(bytes(buf[pos:pos + length]))
        self.stats.ignored += 1
        return length

    def _take_reply(self, reply: bytes) -> None:
        """Learn from the replies the handshake's last write asks for: the inquiry (packet
        layout) and, before the first packet, the unit's calibration."""
        if reply[:2] == bytes([ACK, INQUIRY_RESPONSE]):
            self._inquiry = parse_inquiry(reply[2:])
            self.layout = None
        elif self._last_ticks is None and reply[1:2] == bytes([LN_ACCEL_CALIBRATION_RESPONSE]):
            self._accel_block, self.layout = reply[2:], None
        elif self._last_ticks is None and reply[1:2] == bytes([GYRO_CALIBRATION_RESPONSE]):
            self._gyro_block, self.layout = reply[2:], None

    def _packet(self, buf: bytearray, pos: int, raw: list) -> int | None:
        layout = self.layout or self._make_layout()
        if layout is None:
            return 0
        length = layout.length
        if len(buf) - pos < length:
            return None
        ticks = self._ticks(buf, pos)
        first = self._last_ticks is None
        periods = 1 if first else self._periods(self._last_ticks, ticks)
        if not periods:
            return 0
        # A few periods after the last packet, the next packet confirms it; the first one, or
        # one far away (lost packets, or noise that looks like a packet), needs a run of them.
        near = not first and periods <= NEAR_PERIODS
        whole = self._whole(buf, pos, ticks, 1 if near else CHAIN)
        if not whole:
            return whole
        if not first:
            self._elapsed += (ticks - self._last_ticks) % self._modulus
            self.stats.dropped += periods - 1
        self._last_ticks, self._synced, self._in_corrupt_region = ticks, True, False
        raw.append([self._elapsed, *layout.values(bytes(buf[pos:pos + length]))])
        return length

    def _whole(self, buf: bytearray, pos: int, ticks: int, chain: int) -> bool | None:
        """Whether the candidate at ``pos`` stamped ``ticks`` is a whole packet: no packet of
        the next few periods starts inside it (it would have lost bytes), and ``chain``
        packets on the grid follow it, right after it or past some garbage. None: more bytes
        are needed."""
        end = pos + self.layout.length
        if len(buf) < end + 1 + TIMESTAMP_BYTES and not self._final:
            return None
        inside = self._starts_inside(buf, pos, ticks, DEPTH)
        if inside is not False:
            return None if inside is None else False
        if self._synced and buf[end:end + 1] and buf[end] in REPLY_STARTS:
            reply = self._reply_then_packet(buf, end)
            if reply is not False:
                return reply
        return self._continues(buf, end, ticks, chain)

    def _reply_then_packet(self, buf: bytearray, at: int) -> bool | None:
        """A reply at ``at`` (between packets, in step with the stream) followed by a packet,
        another reply or the end of a finished stream."""
        length = reply_length(buf, at)
        if not length:
            return None if length is None else False
        after = at + length
        if after >= len(buf):
            return True if self._final else None
        return buf[after] == DATA_PACKET or buf[after] in REPLY_STARTS

    def _continues(self, buf: bytearray, end: int, ticks: int, chain: int) -> bool | None:
        """``chain`` packets on the grid after ``ticks`` from ``end`` on, or past some garbage
        (then at least two)."""
        follows = self._follows(buf, end, ticks, chain)
        if follows is not False:
            return follows
        for at in range(end + 1, min(len(buf), end + SEARCH_BYTES)):
            if buf[at] == DATA_PACKET:
                follows = self._follows(buf, at, ticks, max(chain, 2), NEAR_PERIODS)
                if follows is not False:
                    return follows
        return None if len(buf) < end + SEARCH_BYTES and not self._final else False

    def _starts_inside(self, buf: bytearray, pos: int, ticks: int, depth: int) -> bool | None:
        """Whether a packet of the next few periods after ``ticks`` starts inside the one at
        ``pos``: one followed by a packet on the grid, or one that lost bytes in turn (up to
        ``depth`` in a row)."""
        end = pos + self.layout.length
        for at in range(pos + 1, min(end, len(buf) - TIMESTAMP_BYTES)) if depth else ():
            if buf[at] != DATA_PACKET:
                continue
            then = self._ticks(buf, at)
            if not self._periods(ticks, then, NEAR_PERIODS):
                continue
            real = self._follows(buf, at + self.layout.length, then, 1)
            if real is False:
                real = self._starts_inside(buf, at, then, depth - 1)
            if real is not False:
                return real
        return False

    def _follows(self, buf: bytearray, at: int, ticks: int, chain: int,
                 most: int | None = None) -> bool | None:
        """``chain`` packets on the grid from ``at`` on, the first at most ``most`` periods
        after ``ticks``; the end of a finished stream ends the run early."""
        for link in range(chain):
            if at == len(buf) and self._final:
                return True
            if at + 1 + TIMESTAMP_BYTES > len(buf):
                return False if self._final else None
            if buf[at] != DATA_PACKET:
                return False
            then = self._ticks(buf, at)
            if not self._periods(ticks, then, most if link == 0 else NEAR_PERIODS):
                return False
            at, ticks = at + self.layout.length, then
        return True

    def _skip(self) -> None:
        if not self._in_corrupt_region:
            self.stats.malformed += 1
            self._in_corrupt_region = True
        self.stats.skipped_bytes += 1
        self._synced = False

    def finish(self) -> np.ndarray:
        """The stream has ended: the packets still held (no bytes came after them to confirm
        them) are decoded as far as they end the stream on the grid; an unfinished packet is
        counted as truncated. Returns their rows."""
        self._final = True
        rows = self._decode()
        self.stats.frames += len(rows)
        super().finish()
        return rows

    # -- helpers ----------------------------------------------------------------------------
    @property
    def _modulus(self) -> int:
        return 1 << (8 * TIMESTAMP_BYTES)  # the timestamp wraps every 512 s

    def _ticks(self, buf, pos: int) -> int:
        return int.from_bytes(buf[pos + 1:pos + 1 + TIMESTAMP_BYTES], "little")

    def _periods(self, last: int, ticks: int, most: int | None = None) -> int:
        """Whole sample periods from ``last`` to ``ticks``, at most ``most`` (default: half
        the timestamp's range, past which a wrap and a reorder look alike); 0: off the grid."""
        divider = self.layout.inquiry.divider
        step = (ticks - last) % self._modulus
        periods = round(step / divider)
        on_grid = abs(step - periods * divider) <= GRID_TOLERANCE_TICKS
        most = self._modulus // (2 * divider) if most is None else most
        return periods if on_grid and 1 <= periods <= most else 0

    def _make_layout(self) -> Layout | None:
        inquiry = self._inquiry
        if inquiry is None or not all(c in inquiry.channels for c in (*LN_ACCEL, *GYRO, *MAG)):
            return None
        accel = parse_calibration(self._accel_block or b"", gyro=False) \
            or default_accel_calibration()
        gyro = parse_calibration(self._gyro_block or b"", gyro=True) \
            or default_gyro_calibration(inquiry.gyro_range)
        self.layout = Layout(inquiry, accel, gyro)
        self.device_info.update(_layout_info(self.layout))
        return self.layout

    def _rows(self, raw: list) -> np.ndarray:
        if not raw:
            return np.empty((0, ROW_WIDTH))
        table = np.asarray(raw, float)
        return np.column_stack([table[:, 0] / CLOCK_HZ, self.layout.scale(table[:, 1:])])


def _layout_info(layout: Layout) -> dict[str, str]:
    """What the recording says about the layout and scaling the decoder uses."""
    inquiry = layout.inquiry
    info = {"rate_hz": f"{inquiry.rate_hz:g}", "sampling_divider": str(inquiry.divider),
            "mag_unit": "counts", "mag_chip": inquiry.mag_chip,
            "gyro_range_deg_s": str(GYRO_RANGES_DPS[inquiry.gyro_range]),
            "calibration": "unit" if layout.accel.source == layout.gyro.source == "unit"
            else "defaults",
            "accel_calibration": layout.accel.describe(),
            "gyro_calibration": layout.gyro.describe(),
            "channels": " ".join(f"{c:02x}" for c in inquiry.channels)}
    if inquiry.mag_chip_rate_hz:  # the chip's own rate: packets in between repeat its reading
        info["mag_chip_rate_hz"] = f"{inquiry.mag_chip_rate_hz:g}"
    return info


# -- handshake -----------------------------------------------------------------------------
def divider_for(rate_hz: float) -> int:
    """The integer divider of 32768 Hz whose rate is nearest ``rate_hz``."""
    if not (math.isfinite(rate_hz) and CLOCK_HZ / 65535 <= rate_hz <= CLOCK_HZ):
        raise InputError(f"--rate {rate_hz:g} Hz is not a Shimmer3 sampling rate: use "
                         f"{CLOCK_HZ / 65535:.2f}..{CLOCK_HZ} Hz (e.g. 102.4 or 204.8)")
    low = max(1, math.floor(CLOCK_HZ / rate_hz))
    return min((low, low + 1), key=lambda d: abs(CLOCK_HZ / d - rate_hz))


def handshake(options: ConnectOptions) -> Handshake:
    """The connect steps (see the module docstring); returns the recording's metadata."""
    divider = divider_for(DEFAULT_RATE_HZ if options.rate_hz is None else options.rate_hz)
    identity = yield from probe()
    if options.configure:
        yield Exchange(bytes([SET_SAMPLING_RATE]) + struct.pack("<H", divider), _ack,
                       what="set sampling rate")
        yield Exchange(bytes([SET_SENSORS, *SENSORS]), _ack, what="set sensors")
    queries = bytes([INQUIRY, GET_LN_ACCEL_CALIBRATION, GET_GYRO_CALIBRATION])
    inquiry = parse_inquiry(_payload((yield Exchange(queries[:1], _answer(INQUIRY_RESPONSE),
                                                     what="inquiry"))))
    missing = [n for n, ids in (("low-noise accelerometer", LN_ACCEL), ("gyroscope", GYRO),
                                ("magnetometer", MAG)) if not set(ids) <= set(inquiry.channels)]
    if missing:
        raise DeviceError(f"the Shimmer3 does not stream its {' and '.join(missing)}: enable "
                          "them in Consensys, or connect with configuration on")
    accel = yield Exchange(queries[1:2], _answer(LN_ACCEL_CALIBRATION_RESPONSE),
                           what="accelerometer calibration", required=False)
    gyro = yield Exchange(queries[2:3], _answer(GYRO_CALIBRATION_RESPONSE),
                          what="gyroscope calibration", required=False)
    # The decoder reads the layout and calibration from the answers to these, in its stream.
    yield Exchange(queries + bytes([START_STREAMING]), None, what="start streaming")
    layout = Layout(inquiry,
                    parse_calibration(_payload(accel), gyro=False) or default_accel_calibration(),
                    parse_calibration(_payload(gyro), gyro=True)
                    or default_gyro_calibration(inquiry.gyro_range))
    return {**identity, **_layout_info(layout)}


def probe() -> Handshake:
    """Identify the unit without changing its configuration: stop streaming (answers are
    only told apart from data on a quiet line), device version, firmware version, name."""
    yield from _stop_and_drain()
    return (yield from _identify())


def _stop_and_drain() -> Handshake:
    yield Exchange(bytes([STOP_STREAMING]), _stopped, timeout_s=0.5, what="stop streaming",
                   required=False)
    return {}


def _identify() -> Handshake:
    """Device version, firmware version and name (refused: not a Shimmer3 on LogAndStream)."""
    replies = []
    for step in (Exchange(bytes([GET_DEVICE_VERSION]), _answer(DEVICE_VERSION_RESPONSE),
                          what="device version"),
                 Exchange(bytes([GET_FW_VERSION]), _answer(FW_VERSION_RESPONSE),
                          what="firmware version"),
                 Exchange(bytes([GET_SHIMMERNAME]), _answer(SHIMMERNAME_RESPONSE),
                          timeout_s=0.5, what="name", required=False)):
        replies.append((yield step))
    return _identity(*replies)


def _identity(version: bytes, firmware: bytes, name: bytes) -> dict[str, str]:
    """Model, firmware and unit id from the three replies; DeviceError for a unit this
    protocol cannot read (a Shimmer3R, firmware other than a recent LogAndStream)."""
    hardware = _payload(version)[0]
    if hardware != HW_SHIMMER3:
        raise DeviceError(f"the unit reports hardware version {hardware}, not a Shimmer3 "
                          f"({HW_SHIMMER3}; 10 is a Shimmer3R, which this protocol does not "
                          "read)")
    lineage, *version_number = struct.unpack("<HHBB", _payload(firmware))
    number = ".".join(map(str, version_number))
    if lineage != FW_LOGANDSTREAM or tuple(version_number) < THREE_BYTE_TIMESTAMP_FROM:
        raise DeviceError(f"the Shimmer3 runs firmware {lineage} v{number} (3 is LogAndStream,"
                          " 1 BtStream, 2 SDLog): install LogAndStream v"
                          f"{'.'.join(map(str, THREE_BYTE_TIMESTAMP_FROM))} or later with "
                          "Consensys")
    said = {"model": "Shimmer3", "firmware": f"LogAndStream v{number}"}
    unit = _payload(name)[1:].decode("ascii", "replace").strip()
    if unit and unit.isprintable():
        said["unit_id"] = unit
    return said


def farewell() -> bytes:
    """Sent when the acquisition stops: the unit stops streaming (and answers ACK)."""
    return bytes([STOP_STREAMING])


def _stopped(received: bytes) -> int | None:
    """A unit that was not streaming answers a bare ACK at once; one that was streams on for a
    moment, so the step waits its whole timeout and the stale packets are drained."""
    return 1 if received == bytes([ACK]) else None


def _ack(received: bytes) -> int | None:
    """A configuration write's bare ACK; NACK is a refusal."""
    if not received:
        return None
    if received[0] == NACK:
        raise DeviceError("the Shimmer3 refused the setting (NACK): it is still sensing, e.g. "
                          "logging to its SD card; stop logging (or undock it) and reconnect")
    return 1 if received[0] == ACK else _unexpected(received)


def _answer(opcode: int):
    """The expect function of a query answered ``ACK opcode payload``; found wherever it
    starts, as a unit that streams puts it between its data packets."""
    def expect(received: bytes) -> int | None:
        if received == bytes([NACK]):  # (a streaming unit's bytes before the answer vary)
            raise DeviceError(f"the Shimmer3 refused query 0x{opcode - 1:02x} (NACK)")
        start = received.find(bytes([ACK, opcode]))
        length = reply_length(received, start) if start >= 0 else None
        return start + length if length else None
    return expect


def _unexpected(received: bytes) -> None:
    raise DeviceError(f"the unit answered {received[:8].hex(' ')}, not as a Shimmer3 running "
                      "LogAndStream does: check the protocol and the port")


def _payload(reply: bytes) -> bytes:
    """A query's answer after ``ACK opcode`` (b"" when it never came)."""
    return reply[2:]


# -- device model (the emulator's Shimmer3) ----------------------------------------------------
ARGUMENTS = {SET_SAMPLING_RATE: 2, SET_SENSORS: 3}  # commands with arguments that it serves
FIRMWARE = (FW_LOGANDSTREAM, 0, 16, 9)              # identifier, major, minor, patch
STORED_RATE_HZ = 51.2                               # the unit's rate before it is configured


class Shimmer3Device:
    """An emulated Shimmer3 running LogAndStream: answers the commands the recorder sends as
    the firmware does (ACK first, then the response; NACK for a configuration write while it
    logs to its card; unknown bytes are ignored), and makes one data packet per sample.

    ``rate_hz``: its stored sampling rate (until the recorder sets one); ``sensors``: its stored
    SENSORS0..2 (default: accelerometer, gyroscope, magnetometer and battery voltage, so that
    a recorder that does not configure it meets a channel it must skip); ``mag_chip``
    ``"LSM303DLHC"`` (axes X, Z, Y, big-endian) or ``"LSM303AHTR"``; ``mag_chip_rate_hz``: the
    magnetometer chip's rate (None: a fresh reading in every packet), the packets in between
    repeat its last reading; ``calibrated=False``: its calibration was never written (blocks of
    0xFF; it then converts by the defaults); ``logging``: it logs to its SD card;
    ``name``: its Shimmer name (default ``Shimmer_<seed>``); ``streaming``: still streaming
    from an earlier session; ``answers=False``: its receive line is dead (it never answers).
    Its own calibration differs from the defaults by a few counts per seed.
    """

    def __init__(self, rate_hz: float | None = None, seed: int = 0, *,
                 sensors: tuple[int, int, int] = (0xE0, 0x20, 0x00), mag_chip: str = "LSM303DLHC",
                 mag_chip_rate_hz: float | None = None, calibrated: bool = True,
                 logging: bool = False, name: str | None = None, gyro_range: int = 1,
                 streaming: bool = False, answers: bool = True):
        if mag_chip not in ("LSM303DLHC", "LSM303AHTR"):
            raise InputError(f"mag_chip {mag_chip!r}: use LSM303DLHC or LSM303AHTR")
        self.divider = divider_for(rate_hz or STORED_RATE_HZ)
        self.sensors, self.mag_chip = tuple(sensors), mag_chip
        self.mag_chip_rate_hz = mag_chip_rate_hz
        self.logging, self.streaming, self.answers = logging, streaming, answers
        self.name = f"Shimmer_{seed:04d}" if name is None else name
        rate_code = 7 if mag_chip_rate_hz is None else min(
            range(8), key=lambda c: abs(LSM303DLHC_MAG_RATES_HZ[c] - mag_chip_rate_hz))
        self.config = bytes([0x00, 0x00, 0x20 | rate_code << 2 | gyro_range & 3, 0x00])
        rng = np.random.default_rng([seed, 3])
        accel, gyro = default_accel_calibration(), default_gyro_calibration(gyro_range)
        if calibrated:
            accel = Calibration(tuple(2047.0 + rng.integers(-40, 41, 3)),
                                tuple(83.0 + rng.integers(-3, 4, 3)), DEFAULT_ALIGNMENT, "unit")
            gyro = Calibration(tuple(float(v) for v in rng.integers(-30, 31, 3)),
                               tuple(np.round(gyro.sensitivity[0] * rng.uniform(0.98, 1.02, 3),
                                              2)), DEFAULT_ALIGNMENT, "unit")
        self.calibrated, self.accel, self.gyro = calibrated, accel, gyro
        self._first_ticks = int(rng.integers(1, 1 << 23))  # its clock runs since power-on
        self._pending = bytearray()
        self._held_mag: list[int] = [0, 0, 0]
        self._mag_sample: int | None = None

    @property
    def rate_hz(self) -> float:
        return CLOCK_HZ / self.divider

    @property
    def unit_id(self) -> str:
        return self.name

    @property
    def channels(self) -> tuple[int, ...]:
        """The channel list in packet order, as ShimSens_configureChannels builds it."""
        s0, s1 = self.sensors[0], self.sensors[1]
        mag = (MAG[0], MAG[2], MAG[1]) if self.mag_chip == "LSM303DLHC" else MAG
        return tuple([*(LN_ACCEL if s0 & 0x80 else ()), *((0x03,) if s1 & 0x20 else ()),
                      *(GYRO if s0 & 0x40 else ()), *((0x04, 0x05, 0x06) if s1 & 0x10 else ()),
                      *(mag if s0 & 0x20 else ())])

    # -- commands ---------------------------------------------------------------------------
    def receive(self, data: bytes) -> bytes:
        """The bytes the unit sends back to ``data`` (commands may arrive in pieces)."""
        if not self.answers:
            return b""
        self._pending += data
        out = bytearray()
        while self._pending:
            command = self._pending[0]
            need = 1 + ARGUMENTS.get(command, 0)
            if len(self._pending) < need:
                break
            args = bytes(self._pending[1:need])
            del self._pending[:need]
            out += self._answer(command, args)
        return bytes(out)

    def _answer(self, command: int, args: bytes) -> bytes:
        if command in ARGUMENTS and (self.logging or self.streaming):
            return bytes([NACK])  # ShimBt_isCmdBlockedWhileSensing
        if command == SET_SAMPLING_RATE:
            self.divider = max(1, int.from_bytes(args, "little"))
        elif command == SET_SENSORS:
            self.sensors = tuple(args)
        elif command == START_STREAMING:
            self.streaming = True
        elif command == STOP_STREAMING:
            self.streaming = False
        replies = {INQUIRY: self._inquiry, GET_DEVICE_VERSION: lambda: bytes(
            [DEVICE_VERSION_RESPONSE, HW_SHIMMER3]), GET_FW_VERSION: lambda: bytes(
            [FW_VERSION_RESPONSE]) + struct.pack("<HHBB", *FIRMWARE),
            GET_SHIMMERNAME: lambda: bytes([SHIMMERNAME_RESPONSE, len(self.name)])
            + self.name.encode("ascii"),
            GET_LN_ACCEL_CALIBRATION: lambda: bytes([LN_ACCEL_CALIBRATION_RESPONSE])
            + self._block(self.accel, gyro=False),
            GET_GYRO_CALIBRATION: lambda: bytes([GYRO_CALIBRATION_RESPONSE])
            + self._block(self.gyro, gyro=True)}
        if command in replies:
            return bytes([ACK]) + replies[command]()
        known = (SET_SAMPLING_RATE, SET_SENSORS, START_STREAMING, STOP_STREAMING)
        return bytes([ACK]) if command in known else b""  # unknown bytes: silently dropped

    def _inquiry(self) -> bytes:
        channels = self.channels
        return bytes([INQUIRY_RESPONSE]) + struct.pack("<H", self.divider) + self.config \
            + bytes([len(channels), 1, *channels])

    def _block(self, cal: Calibration, *, gyro: bool) -> bytes:
        return calibration_block(cal, gyro=gyro) if self.calibrated else b"\xff" * 21

    # -- data -------------------------------------------------------------------------------
    def frames(self, time_s, gyr, acc, mag) -> list[bytes]:
        """One data packet per sample (``gyr`` rad/s, ``acc`` m/s^2, ``mag`` counts; a NaN
        field row repeats the last reading, as the firmware does)."""
        time_s = np.atleast_1d(np.asarray(time_s, float))
        ticks = (self._first_ticks + np.rint(time_s * CLOCK_HZ).astype(np.int64)) % (1 << 24)
        acc_counts = self._counts(self.accel, np.atleast_2d(acc), 0, 4095)
        gyr_counts = self._counts(self.gyro, np.degrees(np.atleast_2d(gyr)), -32768, 32767)
        channels = self.channels
        frames = []
        for t, tick, a, g, m in zip(time_s, ticks.tolist(), acc_counts, gyr_counts,
                                    np.atleast_2d(mag), strict=False):
            values = {**dict(zip(LN_ACCEL, a, strict=True)), **dict(zip(GYRO, g, strict=True)),
                      **dict(zip(MAG, self._mag(t, m), strict=True)), 0x03: 2600}
            frames.append(bytes([DATA_PACKET]) + tick.to_bytes(3, "little") + b"".join(
                self._pack(c, values.get(c, 0)) for c in channels))
        return frames

    def corrupt(self, frame: bytes) -> bytes:
        """A damaged packet: three bytes lost inside it (a UART overrun on the unit)."""
        return frame[:6] + frame[9:]

    def garbage(self, rng: np.random.Generator) -> bytes:
        return rng.integers(0, 256, rng.integers(1, 40), dtype=np.uint8).tobytes()

    @staticmethod
    def _counts(cal: Calibration, values: np.ndarray, low: int, high: int) -> list[list[int]]:
        """Physical values to counts: ``u = K R c + b`` (the inverse of the decoder's model)."""
        counts = values @ (np.diag(cal.sensitivity) @ np.asarray(cal.alignment, float)).T \
            + np.asarray(cal.offset)
        return np.clip(np.rint(counts), low, high).astype(int).tolist()

    def _mag(self, t: float, field) -> list[int]:
        sample = None if self.mag_chip_rate_hz is None else math.floor(
            t * self.mag_chip_rate_hz + 1e-9)
        if np.all(np.isfinite(field)) and (sample is None or sample != self._mag_sample):
            self._held_mag = np.clip(np.rint(field), -32768, 32767).astype(int).tolist()
            self._mag_sample = sample
        return self._held_mag

    def _pack(self, channel: int, value: int) -> bytes:
        if channel in GYRO or (channel in MAG and self.mag_chip == "LSM303DLHC"):
            return struct.pack(">h", value)
        if channel in MAG:
            return struct.pack("<h", value)
        return struct.pack("<H", value) if WIDTHS[channel] == 2 else bytes(WIDTHS[channel])
