"""Acquisition from a sensor unit: a reader thread on pyserial feeding a bounded ring buffer.

Typical use (a Python prompt, the CLI, or a GUI polling on a timer)::

    acq = Acquisition("/dev/ttyUSB0", "binary-v1")      # or Acquisition.simulated()
    acq.start()                                        # opens the port; InputError if it cannot
    acq.record_to("rec.csv")                           # optional: stream to disk
    # or acq.record_identified(lambda info: Path(info.get("unit_id", "unit") + ".csv"))
    samples = acq.buffer.drain()                       # new samples since the last drain
    acq.stats.samples, acq.stats.crc_errors            # counters (a consistent snapshot)
    event = acq.events.get_nowait()                    # connected / disconnected / stopped
    acq.stop()

Time stamps (``time_s``, first sample at 0): ``binary-v1`` and ``csv`` carry a device clock,
used as it is (unwrapped). ``motioncal`` lines carry none, so they are stamped
``index / nominal rate``; when the stream stalls (the nominal clock falls more than
``STALL_S`` behind the arrival clock) the clock is re-anchored to the arrival time, which shows
as a gap in ``time_s`` rather than compressing the stall away. Arrival times
(``time.monotonic()`` when the bytes were read) are kept in the buffer for latency checks.

Identification: what the unit says about itself in the stream (``unit_id``; see
:mod:`magcal.device.protocols`) is in :attr:`Acquisition.device_info` as it arrives.
:meth:`Acquisition.record_identified` holds the samples back (in memory, up to
``IDENTIFY_WAIT_S`` after the first one) until the unit has identified itself, then opens the
recording where a callback says (e.g. ``DIR/<unit_id>.csv``) with ``# unit_id:`` in its
header; a unit that does not identify itself in time is recorded without one.

Units that must be asked before they stream (the Xsens MTi, the Shimmer3: a protocol with a
``handshake`` in :data:`magcal.device.protocols.PROTOCOL_INFO`) are connected by the reader
thread itself, never the caller's: it drives the protocol's handshake
(:mod:`magcal.device.handshake`; ``configure=False`` just listens), emitting a ``handshake``
event per step, then ``connected``; the metadata the unit gave (``unit_id``, ``model``,
``rate_hz``, ``mag_rate_hz``...) goes into :attr:`device_info` and every recording's header.
A unit that does not answer, or refuses, ends the reader with a ``failed`` event whose message
names the port, the protocol, the baud rate and what to check (also in :attr:`failure`).
:meth:`stop` sends the protocol's ``farewell()`` (e.g. stop streaming) before closing.

The reader uses blocking reads with a timeout; a ``socket://`` port (pyserial's reports only
"something is waiting") reads everything available at once rather than byte by byte.

Thread-safety: all public methods may be called from any thread. The reader thread is the only
one touching the port, the decoder and the writer. ``on_event`` callbacks run in the reader
thread (or in the thread calling :meth:`start`): a GUI should rather poll :attr:`events`.
No public call blocks longer than a read timeout (0.1 s) plus a thread join, except opening a
network URL in :meth:`start`.
"""

from __future__ import annotations

import os
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np
import serial
from serial.urlhandler import protocol_socket

from ..errors import InputError
from ..recording import Recording
from ..sensors import SensorDescription
from ..serialise import utc_now
from .handshake import ConnectOptions, Exchange, HandshakeError, run_handshake
from .protocols import (
                        PROTOCOL_INFO,
                        DecoderStats,
                        check_protocol,
                        make_decoder,
                        sensor_for_protocol,
)
from .writer import RecordingWriter

READ_TIMEOUT_S = 0.1
STALL_S = 0.5
BUFFER_COLUMNS = 11  # time_s, gyr(3), acc(3), mag(3), arrival
IDENTIFY_WAIT_S = 1.2  # over twice the emulator's identification interval (0.5 s)
MAX_CHUNK = 65536
_SAID_IN_STREAM = ("unit_id", "model", "rate_hz", "mag_rate_hz")  # header keys a unit may say


@dataclass(frozen=True)
class DeviceEvent:
    """``kind``: ``"handshake"`` (a step of a unit's connect handshake), ``"connected"``,
    ``"failed"`` (the unit did not answer its handshake or refused it: the reader has ended,
    ``cause`` names the step), ``"disconnected"`` (the port failed or closed: ``cause`` says
    why), ``"stopped"`` (:meth:`Acquisition.stop`) or ``"error"`` (e.g. the recording could not
    be written)."""

    kind: str
    message: str
    cause: str = ""
    time: float = field(default_factory=time.monotonic)


@dataclass(frozen=True)
class AcquisitionStats:
    samples: int = 0          # good samples received
    rate_hz: float = 0.0      # achieved rate (arrival clock)
    elapsed_s: float = 0.0    # since start()
    crc_errors: int = 0
    malformed: int = 0
    dropped: int = 0          # seq gaps: samples the unit sent that never arrived
    ignored: int = 0
    bytes: int = 0
    skipped_bytes: int = 0
    truncated: int = 0
    overruns: int = 0         # samples that left the ring buffer before anyone drained them
    info: int = 0             # identification frames or lines received
    decode_s: float = 0.0     # reader thread's wall time decoding and queueing for the writer
    max_decode_ms: float = 0.0  # the longest of those for one read

    def as_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass
class Samples:
    """A block of samples in recording units; ``arrival`` is ``time.monotonic()`` at reading."""

    time: np.ndarray
    gyr: np.ndarray
    acc: np.ndarray
    mag: np.ndarray
    arrival: np.ndarray

    @classmethod
    def from_table(cls, table: np.ndarray) -> Samples:
        return cls(table[:, 0], table[:, 1:4], table[:, 4:7], table[:, 7:10], table[:, 10])

    def __len__(self) -> int:
        return len(self.time)

    def to_recording(self, meta: dict[str, str] | None = None) -> Recording:
        return Recording(self.time, self.gyr, self.acc, self.mag, meta=dict(meta or {}))


class SampleBuffer:
    """A preallocated ring buffer of the latest ``capacity`` samples (thread-safe)."""

    def __init__(self, capacity: int):
        self.capacity = int(capacity)
        self._data = np.zeros((self.capacity, BUFFER_COLUMNS))
        self._lock = threading.Lock()
        self.total = 0      # samples ever pushed
        self._drained = 0   # total at the last drain
        self.overruns = 0

    def push(self, table: np.ndarray) -> None:
        table = table[-self.capacity:]
        n = len(table)
        with self._lock:
            start = self.total % self.capacity
            first = min(n, self.capacity - start)
            self._data[start:start + first] = table[:first]
            self._data[:n - first] = table[first:]
            self.total += n

    def drain(self) -> Samples:
        """Samples pushed since the last drain (the latest ``capacity`` if more)."""
        with self._lock:
            new = self.total - self._drained
            self.overruns += max(0, new - self.capacity)
            self._drained = self.total
            return Samples.from_table(self._tail(min(new, self.capacity)))

    def latest(self, n: int) -> Samples:
        """The latest ``n`` samples (fewer at the start), oldest first; does not drain."""
        with self._lock:
            return Samples.from_table(self._tail(min(n, self.total, self.capacity)))

    def clear(self) -> None:
        with self._lock:
            self.total = self._drained = self.overruns = 0

    def _tail(self, n: int) -> np.ndarray:
        end = self.total % self.capacity
        index = np.arange(end - n, end) % self.capacity
        return self._data[index]


class NominalClock:
    """``time_s`` for protocols without a device clock: index / rate, re-anchored on stalls."""

    def __init__(self, rate_hz: float, stall_s: float = STALL_S):
        self.period = 1.0 / rate_hz
        self.stall_s = stall_s
        self._origin: float | None = None
        self._last = -self.period

    def stamp(self, n: int, arrival: float) -> np.ndarray:
        if self._origin is None:
            self._origin = arrival - (n - 1) * self.period
        times = self._last + self.period * np.arange(1, n + 1)
        behind = (arrival - self._origin) - times[-1]
        if behind > self.stall_s:
            times += behind
        self._last = float(times[-1])
        return times


class Acquisition:
    """Streams samples from a unit on ``port`` (a device path or any pyserial URL).

    ``protocol`` defaults to the sensor description's; ``sensor`` (a SensorDescription) to the
    shipped description for the protocol; ``rate_hz`` (the nominal rate, used to stamp text
    protocols; the rate a handshake asks for) to the protocol's or the description's;
    ``baudrate`` to the protocol's (115200). ``configure=False``: a unit with a handshake is
    only listened to, as it streams. :meth:`start` after a disconnect reconnects: the buffer,
    the counters and the time base restart (and the handshake runs again).
    """

    def __init__(self, port: str, protocol: str | None = None,
                 sensor: SensorDescription | None = None, *, rate_hz: float | None = None,
                 baudrate: int | None = None, buffer_seconds: float = 120.0,
                 on_event: Callable[[DeviceEvent], None] | None = None,
                 configure: bool = True):
        self.protocol = protocol or (sensor.protocol if sensor else "binary-v1")
        check_protocol(self.protocol)
        self.info = PROTOCOL_INFO[self.protocol]
        self.sensor = sensor or sensor_for_protocol(self.protocol)
        self.port = str(port)
        self.rate_hz = float(rate_hz or self.info.rate_hz or self.sensor.rate_hz)
        self.baudrate = baudrate or self.info.baudrate
        self.connect_options = ConnectOptions(rate_hz=rate_hz, configure=configure,
                                              baudrate=self.baudrate)
        self.failure = ""  # the message of the latest failed handshake
        if self.info.handshake:  # a pure generator: its first step checks the options now
            next(self.info.handshake(self.connect_options))
        self.buffer = SampleBuffer(max(1, int(buffer_seconds * self.rate_hz)))
        self.events: queue.Queue[DeviceEvent] = queue.Queue()
        self.on_event = on_event
        self.emulator = None  # the EmulatedUnit this acquisition owns (see simulated())
        self._lock = threading.RLock()  # guards decoder, counters and writer
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._writer: RecordingWriter | None = None
        self._pending: _PendingRecording | None = None
        self.last_writer: RecordingWriter | None = None  # the latest recording, kept after close
        self._reset()

    @classmethod
    def simulated(cls, protocol: str = "binary-v1", rate_hz: float | None = None,
                  **unit_options) -> Acquisition:
        """An acquisition from a new :class:`EmulatedUnit` (a real pty, or the loopback socket
        where ptys are missing, + pyserial) that starts
        streaming when :meth:`start` has opened its port; stopping the acquisition stops the
        unit. ``unit_options`` go to EmulatedUnit (``seconds``, ``garbage``, ``seed``...)."""
        from .emulator import EmulatedUnit
        unit = EmulatedUnit(protocol, rate_hz, **unit_options).start(paused=True)
        acq = cls(unit.port, protocol, unit.sensor, rate_hz=rate_hz or unit.rate_hz,
                  baudrate=getattr(unit.device, "baudrate", None))
        acq.emulator = unit
        return acq

    # -- control ----------------------------------------------------------------------------
    def start(self) -> None:
        """Open the port and start reading; raises InputError when the port cannot be opened."""
        if self.running:
            return
        self._reset()
        self._serial = open_port(self.port, self.baudrate)
        self._read = chunk_reader(self._serial)
        self._stop.clear()
        self._started = time.monotonic()
        self._thread = threading.Thread(target=self._run, name=f"acquisition {self.port}",
                                        daemon=True)
        self._thread.start()
        if self.emulator:
            self.emulator.resume()  # the simulated unit streams from sample 0 once we listen
        if not self.info.handshake:
            self._emit("connected", f"reading {self.protocol} from {self.port}")

    def stop(self, timeout: float = 2.0) -> None:
        """Stop reading, close the port and any recording; also stops an owned emulator."""
        self._stop.set()
        if self._thread:
            self._thread.join(timeout)
        if self.emulator:
            self.emulator.stop()

    @property
    def running(self) -> bool:
        return bool(self._thread and self._thread.is_alive())

    def wait(self, timeout: float | None = None) -> bool:
        """Wait for the reader to end (disconnect or stop); True when it has."""
        if self._thread:
            self._thread.join(timeout)
        return not self.running

    def __enter__(self) -> Acquisition:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    # -- recording --------------------------------------------------------------------------
    def record_to(self, path: str | Path, meta: dict | None = None) -> RecordingWriter | None:
        """Stream every sample from now on to ``path`` (see :mod:`magcal.device.writer`).
        Before a unit's handshake has completed the file is opened with its first sample,
        so that its header has what the unit said (then None is returned)."""
        if self.info.handshake and not self._connected:
            self.record_identified(lambda info: Path(path), meta, wait_s=0.0)
            return None
        writer = RecordingWriter(path, {**self.recording_meta(), **(meta or {})})
        with self._lock:
            previous, self._writer, self._pending = self._writer, writer, None
            self.last_writer = writer
        if previous:
            previous.close(self.stats.as_dict(), "replaced by a new recording")
        return writer

    def record_identified(self, choose_path: Callable[[dict[str, str]], Path],
                          meta: dict | None = None, wait_s: float = IDENTIFY_WAIT_S) -> None:
        """Record every sample from now on, to the path ``choose_path(device_info)`` returns
        once the unit has said its ``unit_id`` or ``wait_s`` after the first sample (or at the
        end of the stream); called in the reader thread. A ``unit_id`` in ``meta`` wins over
        the unit's. The file is only made if a sample arrives; an InputError from
        ``choose_path`` or the writer becomes an ``error`` event."""
        pending = _PendingRecording(choose_path, {"started_utc": utc_now(), **(meta or {})},
                                    wait_s)
        self.stop_recording()
        with self._lock:
            self._pending = pending

    def stop_recording(self) -> None:
        with self._lock:
            self._open_pending(force=True)
            writer, self._writer = self._writer, None
        if writer:
            writer.close(self.stats.as_dict(), "stopped")

    def discard_recording(self) -> None:
        """Drop the recording: held samples, and the file if one was opened."""
        with self._lock:
            writer, self._writer, self._pending = self._writer, None, None
        if writer:
            writer.discard()

    @property
    def device_info(self) -> dict[str, str]:
        """What the unit said about itself so far (e.g. ``{"unit_id": "SIM-0003"}``; after a
        handshake also ``model``, ``rate_hz``...)."""
        with self._lock:
            return {**self._decoder.device_info, **self._unit_meta}

    def recording_meta(self) -> dict[str, object]:
        time_base = ("device clock" if self._decoder.has_device_time else
                     f"sample index / nominal rate, re-anchored after stalls over {STALL_S} s")
        said = {k: v for k, v in self._decoder.device_info.items() if k in _SAID_IN_STREAM}
        return {**({"unit_id": said.pop("unit_id")} if "unit_id" in said else {}),
                "port": self.port, "protocol": self.protocol, "sensor": self.sensor.id,
                "model": self.sensor.model, "mag_unit": self.sensor.mag_unit,
                "rate_hz": self.rate_hz, "time_base": time_base, **said, **self._unit_meta}

    # -- state ------------------------------------------------------------------------------
    @property
    def stats(self) -> AcquisitionStats:
        with self._lock:
            counts: DecoderStats = self._decoder.stats
            span = self._last_arrival - self._first_arrival
            rate = (self._samples - 1) / span if self._samples > 1 and span > 0 else 0.0
            elapsed = time.monotonic() - self._started if self._started else 0.0
            return AcquisitionStats(
                samples=self._samples, rate_hz=rate, elapsed_s=elapsed,
                crc_errors=counts.crc_errors, malformed=counts.malformed,
                dropped=counts.dropped, ignored=counts.ignored, bytes=counts.bytes,
                skipped_bytes=counts.skipped_bytes, truncated=counts.truncated,
                overruns=self.buffer.overruns, info=counts.info, decode_s=self._decode_s,
                max_decode_ms=1e3 * self._max_decode_s)

    def _reset(self) -> None:
        with self._lock:
            self._decoder = make_decoder(self.protocol, self.sensor)
            self._clock = NominalClock(self.rate_hz)
            self._samples = 0
            self._first_arrival = self._last_arrival = 0.0
            self._started = 0.0
            self._decode_s = self._max_decode_s = 0.0
            self._unit_meta: dict[str, str] = {}  # what the handshake returned
            self._connected = False  # the handshake (if any) has completed
        self.buffer.clear()

    def _emit(self, kind: str, message: str, cause: str = "") -> None:
        event = DeviceEvent(kind, message, cause)
        self.events.put(event)
        if self.on_event:
            self.on_event(event)

    # -- reader thread ----------------------------------------------------------------------
    def _run(self) -> None:
        cause = failure = ""
        try:
            if self.info.handshake:
                self._connect_unit()
            while not self._stop.is_set():
                data = self._read()
                if data:
                    self._ingest(data, time.monotonic())
                self._tick_writer()
            self._say_farewell()
        except InputError as exc:  # the unit did not answer or refused (DeviceError)
            failure, cause = self._failure_message(exc), str(exc)
        except (serial.SerialException, OSError) as exc:
            cause = str(exc) or type(exc).__name__
        finally:
            self._ingest(None, time.monotonic())
            self._serial.close()
            ended = f"disconnected: {cause}" if cause else "stopped"
            self._close_writer(ended)
            if failure:
                self.failure = failure
                self._emit("failed", failure, cause)
            elif cause:
                self._emit("disconnected", f"{self.port} disconnected ({cause}): check the "
                           "cable and the unit's power, then reconnect", cause)
            else:
                self._emit("stopped", f"stopped reading {self.port}")

    def _connect_unit(self) -> None:
        """Drive the protocol's handshake; the bytes after its last reply are data."""
        def step(ex: Exchange, reply: bytes) -> None:
            answer = "answered" if reply else ("sent" if ex.expect is None else
                                               "no answer, going on")
            self._emit("handshake", f"{self.protocol} on {self.port}: {ex.what} {answer}")
        meta, rest = run_handshake(self.info.handshake(self.connect_options), self._serial.write,
                                   self._read, self._stop.is_set, step)
        with self._lock:
            self._unit_meta = {k: str(v) for k, v in meta.items()}
            if "unit_id" in meta:
                self._decoder.device_info["unit_id"] = str(meta["unit_id"])
            self._connected = not self._stop.is_set()
        if self._stop.is_set():
            return
        said = ", ".join(f"{k} {v}" for k, v in meta.items() if k in ("unit_id", "model",
                                                                    "rate_hz", "mag_rate_hz"))
        self._emit("connected", f"reading {self.protocol} from {self.port}"
                   + (f" ({said})" if said else ""))
        if rest:
            self._ingest(rest, time.monotonic())

    def _failure_message(self, exc: InputError) -> str:
        """One line: where, what happened, what to check (a refusal names its own remedy)."""
        where = f"{self.info.label} on {self.port} ({self.protocol}, {self.baudrate} baud)"
        if not isinstance(exc, HandshakeError):
            return f"{where}: {exc}"
        heard = (f"{exc.received} bytes came that were not an answer: the baud rate or the "
                 "protocol may be wrong" if exc.received else "nothing came back")
        return f"{where}: no answer to {exc.what}; {heard}. Check {self.info.check}."

    def _say_farewell(self) -> None:
        """Tell the unit we are going (e.g. stop streaming); it may already be gone."""
        goodbye = self.info.farewell() if self.info.farewell else b""
        if goodbye:
            try:
                self._serial.write(goodbye)
                self._serial.flush()
            except (serial.SerialException, OSError):
                pass

    def _ingest(self, data: bytes | None, arrival: float) -> None:
        """Decode ``data`` (None: the stream has ended, take what the decoder still held:
        ``finish()`` may return the rows of packets only the end of the stream confirms)."""
        with self._lock:
            rows = self._decoder.feed(data) if data is not None else self._decoder.finish()
            rows = np.empty((0, 10)) if rows is None else rows
            if len(rows):
                self._accept_rows(rows, arrival)
            busy = time.monotonic() - arrival
            self._decode_s += busy
            self._max_decode_s = max(self._max_decode_s, busy)
        if len(rows):
            self.buffer.push(np.column_stack([rows, np.full(len(rows), arrival)]))

    def _accept_rows(self, rows: np.ndarray, arrival: float) -> None:
        if not self._decoder.has_device_time:
            rows[:, 0] = self._clock.stamp(len(rows), arrival)
        if not self._samples:
            self._first_arrival = arrival
        self._samples += len(rows)
        self._last_arrival = arrival
        if self._writer:
            self._writer.write(rows)
        elif self._pending:
            self._pending.hold(rows, arrival)

    def _tick_writer(self) -> None:
        with self._lock:
            self._open_pending()
            writer = self._writer
            if not (writer and writer.flush_due):
                return
            try:
                writer.tick(self.stats.as_dict())
                return
            except OSError as exc:
                self._writer, cause = None, str(exc)
        self._emit("error", f"recording to {writer.path} failed: the disk is full or gone?", cause)

    def _open_pending(self, force: bool = False) -> None:
        """Open a :meth:`record_identified` recording once the unit is known (or ``force``:
        now, as it is); only if a sample arrived. Caller holds the lock."""
        pending = self._pending
        if not pending or not pending.ready(self._decoder.device_info, force):
            return
        self._pending = None
        if not pending.rows:
            return
        try:
            path = pending.choose_path(dict(self._decoder.device_info))
            writer = RecordingWriter(path, {**self.recording_meta(), **pending.meta})
        except InputError as exc:
            self._emit("error", str(exc), "recording not opened")
            return
        for rows in pending.rows:
            writer.write(rows)
        self._writer = self.last_writer = writer

    def _close_writer(self, ended: str) -> None:
        with self._lock:
            self._open_pending(force=True)
            writer, self._writer = self._writer, None
        if writer:
            writer.close(self.stats.as_dict(), ended)


@dataclass
class _PendingRecording:
    """Samples held until the unit has identified itself (Acquisition.record_identified)."""

    choose_path: Callable[[dict[str, str]], Path]
    meta: dict
    wait_s: float
    rows: list[np.ndarray] = field(default_factory=list)
    deadline: float | None = None

    def hold(self, rows: np.ndarray, arrival: float) -> None:
        if self.deadline is None:
            self.deadline = arrival + self.wait_s
        self.rows.append(rows)

    def ready(self, device_info: dict[str, str], force: bool) -> bool:
        known = "unit_id" in device_info or "unit_id" in self.meta
        late = self.deadline is not None and time.monotonic() >= self.deadline
        return force or (bool(self.rows) and (known or late))


def chunk_reader(ser: serial.SerialBase) -> Callable[[], bytes]:
    """A function returning what the port has now, waiting up to its timeout for a byte.

    pyserial's ``in_waiting`` counts queued bytes on serial ports; on ``socket://`` it is only
    0 or 1, so there: one blocking byte, then everything queued without waiting.
    """
    if not isinstance(ser, protocol_socket.Serial):
        return lambda: ser.read(ser.in_waiting or 1)

    def read_socket() -> bytes:
        first = ser.read(1)
        if not first:
            return first
        ser.timeout = 0
        try:
            return first + ser.read(MAX_CHUNK)
        finally:
            ser.timeout = READ_TIMEOUT_S
    return read_socket


def open_port(port: str, baudrate: int = 115200) -> serial.SerialBase:
    """Open a serial port or pyserial URL for reading, with one clear error if impossible."""
    try:
        ser = serial.serial_for_url(port, baudrate=baudrate, timeout=READ_TIMEOUT_S)
    except (serial.SerialException, ValueError, OSError) as exc:
        reason = os.strerror(exc.errno) if getattr(exc, "errno", None) else str(exc)
        raise InputError(f"cannot open port {port} ({reason}): check the device path or URL "
                         "(magcal ports lists serial ports; type virtual ports such as "
                         "/dev/pts/N)") from None
    ser.reset_input_buffer()  # start with fresh samples, not what queued before we opened
    return ser
