"""Sensor-unit wire protocols (CONTRACTS.md section 5): incremental decoders and encoders.

A decoder is fed bytes in chunks of any size and returns the samples those bytes complete, as
an ``(n, 10)`` array of rows ``[device_time_s, gx, gy, gz, ax, ay, az, mx, my, mz]`` in
recording units: rad/s, m/s^2 and the sensor description's magnetometer unit. It never raises
on bad bytes: it resynchronises, and counts every problem in :class:`DecoderStats`.

``device_time_s`` starts at 0 with the first sample for protocols that carry a device clock
(``binary-v1``'s ``t_us``, unwrapped across its 32-bit overflow; the ``csv`` protocol's
``time_s``); it is NaN for ``motioncal``, which has none (the acquisition stamps those).

Encoders do the reverse, one ``bytes`` object per sample, so that the emulator can drop,
corrupt or interleave garbage frame by frame.

**Registry**: :data:`PROTOCOL_INFO` describes every protocol (:class:`ProtocolInfo`). Units that
stream as soon as they are powered (``binary-v1``, ``motioncal``, ``csv``) have an encoder for
the emulator. Units that must be asked first (the Xsens MTi, :mod:`magcal.device.xbus`; the
Shimmer3) have, in their own module, a ``handshake(options)`` generator of
:class:`~magcal.device.handshake.Exchange` steps that the acquisition drives in its reader
thread, a ``farewell()`` sent when it stops, optionally a ``probe()`` generator that identifies
the unit without changing its configuration (:func:`magcal.device.detect`), and a device
model (``<Name>Device``) that the emulator serves: ``receive(data) -> reply bytes``,
``streaming``, ``rate_hz`` (optionally ``mag_rate_hz``, ``unit_id``, ``corrupt(frame)``) and
``frames(time_s, gyr, acc, mag) -> list[bytes]`` (``mag`` rows NaN where no field is sent).
Device models are constructed as ``Device(rate_hz=None, seed=0, **options)``.

**Identification** (an extension of CONTRACTS section 5; readers that do not know it skip it as
noise): a unit may say who it is, repeated in the stream (a reader can join at any time).
``binary-v1``: an info frame ``A5 5A | len=n (u8, 1..64) | type=0x02 | n bytes of UTF-8
"key=value;key=value" | crc16`` (CRC over bytes 2..n+3, as for samples). Text protocols: a line
``# key: value`` (the recording file's metadata syntax). Decoders collect the pairs in
:attr:`Decoder.device_info` (e.g. ``{"unit_id": "SIM-0003"}``) and count them in
``DecoderStats.info``.
"""

from __future__ import annotations

import math
import re
import struct
from binascii import crc_hqx
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

from ..errors import InputError
from ..sensors import DEFAULT_SENSOR, SensorDescription, available_sensors, load_sensor

ROW_WIDTH = 10  # device time + 9 sensor values

SYNC = b"\xa5\x5a"
FRAME_LEN = 30
PAYLOAD_LEN = 24
FRAME_TYPE = 0x01
INFO_TYPE = 0x02
INFO_MAX_LEN = 64  # longest info payload
_HEADER = struct.Struct("<BBHI9h")  # len, type, seq, t_us, 9 x i16 (bytes 2..27)
_CRC = struct.Struct("<H")
_I16 = (-32768, 32767)


def crc16_ccitt_false(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF): binascii's CRC-CCITT from 0xFFFF."""
    return crc_hqx(data, 0xFFFF)


@dataclass
class DecoderStats:
    frames: int = 0         # good samples decoded
    crc_errors: int = 0     # binary frames with a valid header but a wrong CRC
    malformed: int = 0      # lines that do not parse, bad headers, repeated or backward frames
    dropped: int = 0        # seq gaps: samples missing (lost on the way, or rejected above)
    ignored: int = 0        # well-formed lines with no new sample (CSV header, Uni: after Raw:)
    info: int = 0           # identification frames or lines (device_info)
    bytes: int = 0          # bytes received
    skipped_bytes: int = 0  # bytes outside any good frame (garbage, bad frames)
    truncated: int = 0      # 1 when the stream ended inside a frame

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


def sensor_for_protocol(protocol: str) -> SensorDescription:
    """The shipped description for a protocol (the paper's unit first)."""
    check_protocol(protocol)
    for sensor_id in [DEFAULT_SENSOR, *available_sensors()]:
        sensor = load_sensor(sensor_id)
        if sensor.protocol == protocol:
            return sensor
    return load_sensor(DEFAULT_SENSOR)  # csv carries physical units: any description will do


def check_protocol(protocol: str) -> None:
    if protocol not in PROTOCOL_INFO:
        raise InputError(f"unknown protocol '{protocol}': use one of {', '.join(PROTOCOLS)}")


_INFO_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]{0,31}")
_TEXT_INFO = re.compile(rb"#\s*([A-Za-z_][A-Za-z0-9_]*)\s*:\s*(.*)")
MAX_INFO_KEYS = 16


def _info_value(raw: bytes) -> str | None:
    """A printable, single-line value of at most 64 characters, or None."""
    text = raw.decode("utf-8", "replace").strip()
    return text if 0 < len(text) <= 64 and text.isprintable() else None


def _scale_vector(sensor: SensorDescription) -> np.ndarray:
    """Physical units per count for gyr, acc, mag (recording column order)."""
    return np.repeat([sensor.gyro_rad_s_per_lsb, sensor.accel_m_s2_per_lsb,
                      1.0 / sensor.mag_lsb_per_unit], 3)


class Decoder:
    """Base class: keeps the unfinished tail of the stream between :meth:`feed` calls."""

    protocol = ""
    has_device_time = False

    def __init__(self, sensor: SensorDescription | None = None):
        self.sensor = sensor or sensor_for_protocol(self.protocol)
        self.stats = DecoderStats()
        self.device_info: dict[str, str] = {}  # what the unit said about itself (unit_id...)
        self._buf = bytearray()
        self._scale = np.ones(9)  # physical units per wire unit, recording column order

    def feed(self, data: bytes) -> np.ndarray:
        self.stats.bytes += len(data)
        self._buf += data
        rows = self._decode()
        self.stats.frames += len(rows)
        table = np.array(rows, dtype=float).reshape(-1, ROW_WIDTH)
        table[:, 1:] *= self._scale
        return table

    def finish(self) -> np.ndarray | None:
        """The stream has ended: count an unfinished frame as truncated. A decoder that holds
        packets until the next one confirms them returns their rows here."""
        if self._buf.strip(b"\r\n"):
            self.stats.truncated += 1
            self.stats.skipped_bytes += len(self._buf)
        self._buf.clear()

    def _decode(self) -> list[tuple]:
        raise NotImplementedError

    def _add_info(self, pairs: list[tuple[bytes, bytes]]) -> bool:
        """Keep well-formed ``key, value`` pairs; False when none is."""
        good = False
        for key, raw in pairs:
            name, value = key.decode("ascii", "replace").strip(), _info_value(raw)
            if not (_INFO_KEY.fullmatch(name) and value):
                continue
            if name in self.device_info or len(self.device_info) < MAX_INFO_KEYS:
                self.device_info[name] = value
                good = True
        if good:
            self.stats.info += 1
        return good


class BinaryV1Decoder(Decoder):
    """The lab unit's 30-byte frame; a bad header or CRC resynchronises one byte further."""

    protocol = "binary-v1"
    has_device_time = True

    def __init__(self, sensor: SensorDescription | None = None):
        super().__init__(sensor)
        self._scale = _scale_vector(self.sensor)
        self._last_seq: int | None = None
        self._last_t_us = 0
        self._elapsed_us = 0

    def _decode(self) -> list[tuple]:
        buf, stats, rows, pos = self._buf, self.stats, [], 0
        while True:
            start = buf.find(SYNC, pos)
            if start < 0:  # keep a trailing 0xA5: it may be the first half of a sync
                keep_from = len(buf) - 1 if buf.endswith(SYNC[:1]) else len(buf)
                stats.skipped_bytes += keep_from - pos
                pos = keep_from
                break
            stats.skipped_bytes += start - pos
            pos = start
            length = _frame_length(buf[pos + 2:pos + 4])
            if length is None:
                stats.malformed += 1
            elif length == 0 or len(buf) - pos < length:
                break
            elif crc16_ccitt_false(buf[pos + 2:pos + length - 2]) != \
                    _CRC.unpack_from(buf, pos + length - 2)[0]:
                stats.crc_errors += 1
            else:
                if buf[pos + 3] == FRAME_TYPE:
                    row = self._row(*_HEADER.unpack_from(buf, pos + 2)[2:])
                    if row is not None:
                        rows.append(row)
                elif not self._info_frame(bytes(buf[pos + 4:pos + length - 2])):
                    stats.malformed += 1
                pos += length
                continue
            stats.skipped_bytes += 1
            pos += 1
        del buf[:pos]
        return rows

    def _info_frame(self, payload: bytes) -> bool:
        pairs = [item.partition(b"=")[::2] for item in payload.split(b";")]
        return self._add_info(pairs)

    def _row(self, seq: int, t_us: int, *counts: int) -> tuple | None:
        if self._last_seq is not None:
            step = (seq - self._last_seq) & 0xFFFF
            tick = (t_us - self._last_t_us) & 0xFFFFFFFF
            if step == 0 or tick == 0:  # a repeated frame would break strictly increasing time
                self.stats.malformed += 1
                return None
            self.stats.dropped += step - 1
            self._elapsed_us += tick
        self._last_seq, self._last_t_us = seq, t_us
        return (self._elapsed_us * 1e-6, *counts)


def _frame_length(length_and_type: bytes) -> int | None:
    """The whole length of the frame that the bytes after a sync start (0: more bytes needed
    to tell), or None when they cannot start a sample or info frame."""
    if not length_and_type:
        return 0
    length = length_and_type[0]
    if len(length_and_type) < 2:
        return 0 if length == PAYLOAD_LEN or 1 <= length <= INFO_MAX_LEN else None
    if length_and_type[1] == FRAME_TYPE and length == PAYLOAD_LEN:
        return FRAME_LEN
    if length_and_type[1] == INFO_TYPE and 1 <= length <= INFO_MAX_LEN:
        return length + 6  # sync, len, type, payload, crc
    return None


class _LineDecoder(Decoder):
    """Text protocols: one sample per line; CR, LF and CRLF all end a line."""

    MAX_LINE = 512  # longer without a line end: binary noise, drop it

    def _decode(self) -> list[tuple]:
        lines = bytes(self._buf).splitlines()
        tail = b"" if self._buf.endswith((b"\r", b"\n")) or not lines else lines.pop()
        if len(tail) > self.MAX_LINE:
            self.stats.malformed += 1
            self.stats.skipped_bytes += len(tail)
            tail = b""
        self._buf = bytearray(tail)
        rows = []
        for line in lines:
            if line.strip():
                row = self._parse(line.strip())
                if row is not None:
                    rows.append(row)
        return rows

    def _reject(self, line: bytes) -> None:
        self.stats.malformed += 1
        self.stats.skipped_bytes += len(line)

    def _comment(self, line: bytes) -> None:
        """A ``#`` line: identification (``# key: value``) or a comment to ignore."""
        match = _TEXT_INFO.fullmatch(line)
        if not (match and self._add_info([match.groups()])):
            self.stats.ignored += 1

    def _parse(self, line: bytes):
        raise NotImplementedError


def _numbers(fields: list[bytes], parse) -> list | None:
    try:
        values = [parse(f) for f in fields]
    except ValueError:
        return None
    return values if all(math.isfinite(v) for v in values) else None


class MotionCalDecoder(_LineDecoder):
    """``Raw:`` (counts, scaled by the description) or ``Uni:`` (m/s^2, rad/s, uT) lines.

    MotionCal sketches may send both kinds for each sample: the decoder keeps the kind it sees
    first and counts the other as ignored, so no sample is counted twice.
    """

    protocol = "motioncal"
    _KINDS = {b"Raw": int, b"Uni": float}

    def __init__(self, sensor: SensorDescription | None = None):
        super().__init__(sensor)
        self._scales = {b"Raw": _scale_vector(self.sensor), b"Uni": np.ones(9)}
        self._kind: bytes | None = None

    def _parse(self, line: bytes):
        if line.startswith(b"#"):
            return self._comment(line)
        kind, _, body = line.partition(b":")
        fields = body.split(b",")
        known = kind in self._KINDS and len(fields) == 9
        values = _numbers(fields, self._KINDS[kind]) if known else None
        if values is None:
            return self._reject(line)
        if self._kind is None:
            self._kind, self._scale = kind, self._scales[kind]
        if kind != self._kind:
            self.stats.ignored += 1
            return None
        return (math.nan, *values[3:6], *values[0:3], *values[6:9])  # acc, gyr -> gyr, acc


class CsvDecoder(_LineDecoder):
    """``time_s,gyr(3),acc(3),mag(3)`` lines in recording units; a header line is ignored."""

    protocol = "csv"
    has_device_time = True

    def __init__(self, sensor: SensorDescription | None = None):
        super().__init__(sensor)
        self._first_time: float | None = None
        self._last_time = -math.inf

    def _parse(self, line: bytes):
        if line.startswith(b"#"):
            return self._comment(line)
        if line.startswith(b"time_s"):
            self.stats.ignored += 1
            return None
        fields = line.split(b",")
        values = _numbers(fields, float) if len(fields) == ROW_WIDTH else None
        if values is None or values[0] <= self._last_time:
            return self._reject(line)
        self._last_time = values[0]
        if self._first_time is None:
            self._first_time = values[0]
        return (values[0] - self._first_time, *values[1:])


class Encoder:
    """Samples (recording units) to wire frames; also makes the faults the emulator injects."""

    protocol = ""

    def __init__(self, sensor: SensorDescription | None = None):
        self.sensor = sensor or sensor_for_protocol(self.protocol)

    def encode(self, time_s, gyr, acc, mag) -> list[bytes]:
        raise NotImplementedError

    def identify(self, info: dict[str, str]) -> bytes:
        """The unit's identification (see the module docstring): ``# key: value`` lines."""
        end = getattr(self, "line_end", b"\n")
        return b"".join(f"# {k}: {v}".encode() + end for k, v in info.items())

    def corrupt(self, frame: bytes) -> bytes:
        """A damaged copy of a frame that a decoder must reject (text: a broken separator)."""
        return frame.replace(b",", b";", 1)

    def garbage(self, rng: np.random.Generator) -> bytes:
        """Line noise: a line of random bytes (text protocols keep their line framing)."""
        junk = rng.integers(0, 256, rng.integers(1, 40), dtype=np.uint8).tobytes()
        return junk.replace(b"\r", b"").replace(b"\n", b"") + b"\n"

    def _counts(self, gyr, acc, mag) -> np.ndarray:
        values = np.hstack([np.atleast_2d(gyr), np.atleast_2d(acc), np.atleast_2d(mag)])
        return np.rint(values / _scale_vector(self.sensor)).astype(np.int64)


class BinaryV1Encoder(Encoder):
    protocol = "binary-v1"

    def __init__(self, sensor: SensorDescription | None = None, first_seq: int = 0,
                 first_t_us: int = 0):
        super().__init__(sensor)
        self.seq = first_seq
        self._t0_us = first_t_us

    def encode(self, time_s, gyr, acc, mag) -> list[bytes]:
        counts = np.clip(self._counts(gyr, acc, mag), *_I16)
        t_us = (np.rint(np.asarray(time_s) * 1e6).astype(np.int64) + self._t0_us) & 0xFFFFFFFF
        frames = []
        for t, c in zip(np.atleast_1d(t_us).tolist(), counts.tolist(), strict=False):
            body = _HEADER.pack(PAYLOAD_LEN, FRAME_TYPE, self.seq & 0xFFFF, t, *c)
            frames.append(SYNC + body + _CRC.pack(crc16_ccitt_false(body)))
            self.seq += 1
        return frames

    def identify(self, info: dict[str, str]) -> bytes:
        payload = ";".join(f"{k}={v}" for k, v in info.items()).encode()
        if not 1 <= len(payload) <= INFO_MAX_LEN:
            raise InputError(f"unit identification '{payload.decode()}' is longer than "
                             f"{INFO_MAX_LEN} bytes: use a shorter unit id")
        body = bytes((len(payload), INFO_TYPE)) + payload
        return SYNC + body + _CRC.pack(crc16_ccitt_false(body))

    def corrupt(self, frame: bytes) -> bytes:
        return frame[:-2] + bytes([frame[-2] ^ 0xFF, frame[-1]])

    def garbage(self, rng: np.random.Generator) -> bytes:
        return rng.integers(0, 256, rng.integers(1, 40), dtype=np.uint8).tobytes()


class MotionCalEncoder(Encoder):
    protocol = "motioncal"

    def __init__(self, sensor: SensorDescription | None = None, kind: str = "Raw",
                 line_end: bytes = b"\r\n"):
        super().__init__(sensor)
        self.kind, self.line_end = kind, line_end

    def encode(self, time_s, gyr, acc, mag) -> list[bytes]:
        if self.kind == "Raw":
            g, a, m = np.split(self._counts(gyr, acc, mag), 3, axis=1)
            fmt = "{:d}"
        else:
            g, a, m = np.atleast_2d(gyr), np.atleast_2d(acc), np.atleast_2d(mag)
            fmt = "{:.6g}"
        table = np.hstack([a, g, m]).tolist()
        return [(f"{self.kind}:" + ",".join(fmt.format(v) for v in row)).encode() + self.line_end
                for row in table]


class CsvEncoder(Encoder):
    protocol = "csv"

    def encode(self, time_s, gyr, acc, mag) -> list[bytes]:
        table = np.hstack([np.reshape(time_s, (-1, 1)), np.atleast_2d(gyr), np.atleast_2d(acc),
                           np.atleast_2d(mag)])
        return [(f"{row[0]:.6f}," + ",".join(f"{v:.7g}" for v in row[1:]) + "\n").encode()
                for row in table.tolist()]


@dataclass(frozen=True)
class ProtocolInfo:
    """One wire protocol: its name for people, decoder, and how a unit is connected."""

    label: str                       # e.g. "Xsens / Movella MTi (Xbus, MTData2)"
    decoder: type[Decoder]
    handshake: Callable | None = None   # handshake(ConnectOptions) -> Exchange generator
    farewell: Callable[[], bytes] | None = None
    probe: Callable | None = None       # probe() -> Exchange generator: identify, change nothing
    probe_last: bool = False            # detect() probes it after the others: its commands
    # hold bytes that units of single-byte commands could take for their own
    device: type | None = None          # the emulator's device model
    baudrate: int = 115200              # the unit's default
    rate_hz: float | None = None        # default output rate (None: the sensor description's)
    encoder: type[Encoder] | None = None  # units that just stream: the emulator's encoder
    check: str = "that the unit is powered, streaming and connected to this port"


def make_decoder(protocol: str, sensor: SensorDescription | None = None) -> Decoder:
    check_protocol(protocol)
    return PROTOCOL_INFO[protocol].decoder(sensor)


def make_encoder(protocol: str, sensor: SensorDescription | None = None, **options) -> Encoder:
    check_protocol(protocol)
    encoder = PROTOCOL_INFO[protocol].encoder
    if encoder is None:
        raise InputError(f"protocol '{protocol}' has a device model, not an encoder: emulate it "
                         "with EmulatedUnit(protocol=...)")
    return encoder(sensor, **options)


from . import shimmer3, xbus  # noqa: E402  (both build on Decoder above)

PROTOCOL_INFO: dict[str, ProtocolInfo] = {
    "binary-v1": ProtocolInfo("Lab unit (magcal binary frame)", BinaryV1Decoder,
                              encoder=BinaryV1Encoder),
    "motioncal": ProtocolInfo("MotionCal text lines (Adafruit/PJRC sketches)", MotionCalDecoder,
                              encoder=MotionCalEncoder),
    "csv": ProtocolInfo("CSV text lines", CsvDecoder, encoder=CsvEncoder),
    "xsens-mtdata2": ProtocolInfo(
        "Xsens / Movella MTi (Xbus, MTData2)", xbus.XbusDecoder, handshake=xbus.handshake,
        farewell=xbus.farewell, probe=xbus.probe, probe_last=True, device=xbus.MtiDevice,
        baudrate=115200,
        rate_hz=xbus.DEFAULT_RATE_HZ,
        check="that the MTi is powered and on this port, that its baud rate is the one given "
              "(--baud; 115200 by default, 921600 is common) and that no other program (MT "
              "Manager) holds the port"),
    "shimmer3": ProtocolInfo(
        "Shimmer3 (LogAndStream)", shimmer3.Shimmer3Decoder, handshake=shimmer3.handshake,
        farewell=shimmer3.farewell, probe=shimmer3.probe, device=shimmer3.Shimmer3Device,
        baudrate=115200, rate_hz=shimmer3.DEFAULT_RATE_HZ,
        check="that the Shimmer3 is on, paired and bound to this port (rfcomm on Linux, its "
              "outgoing COM port on Windows), runs LogAndStream and is not connected to "
              "Consensys"),
}
PROTOCOLS = tuple(PROTOCOL_INFO)
PROTOCOL_LABELS = {name: info.label for name, info in PROTOCOL_INFO.items()}
STREAMING_PROTOCOLS = tuple(name for name, info in PROTOCOL_INFO.items() if info.encoder)
