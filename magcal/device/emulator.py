"""A simulated sensor unit on a real pseudo-terminal, or on a loopback TCP socket.

:class:`EmulatedUnit` opens a port and a thread streams :class:`magcal.simulate.Simulator`
samples through it, encoded in one of the wire protocols, at a fixed rate. Any serial client
(pyserial, ``magcal record``, the GUI's port list) opens :attr:`EmulatedUnit.port` like a
USB-serial adapter, so everything downstream runs the real stack. Two transports:

* ``pty``: a pseudo-terminal (raw mode: no echo, no CR/LF translation); the port is its path.
* ``socket``: a TCP server on 127.0.0.1 only (never another address); the port is the pyserial
  URL ``socket://127.0.0.1:PORT``. For systems without ptys (Windows): chosen by
  :func:`default_transport` where ptys are missing; ``MAGCAL_EMULATOR_TRANSPORT=pty|socket``
  forces one. One client at a time; a new one may connect after the previous one left.

Each seed is its own unit (:func:`unit_config`): seed 0 is the paper's unit as
``magcal simulate`` makes it; any other seed draws its own magnetometer calibration, gyro
bias, mounting (heading, lever arm) and motion timing, so that several emulated units side by
side are distinguishable and each has its own truth (:attr:`EmulatedUnit.truth`). The unit
identifies itself in the stream every ``ID_INTERVAL_S`` (``unit_id``, default
``SIM-<seed>``; see :mod:`magcal.device.protocols`), so a recorder joining at any time learns
who it is within that time (socket: also first thing to each new client).

Units that must be asked before they stream (a protocol with a device model in
:data:`magcal.device.protocols.PROTOCOL_INFO`: the MTi's :class:`~magcal.device.xbus.MtiDevice`)
are served by their model: the emulator reads what the client writes, sends back what
``device.receive`` answers, and streams ``device.frames`` only while ``device.streaming``, at
the rate the client configured (``device.rate_hz``; the field at ``device.mag_rate_hz``:
``mag`` rows are NaN between field samples). A new rate restarts the simulated motion.
``device_options`` go to the model (e.g. ``streaming=False``: a unit in config mode).

Faults, each drawn per frame from a seeded generator: ``garbage`` (a burst of line noise before
the frame), ``drop`` (the frame is not sent; binary-v1's ``seq`` still advances, as on a unit
whose radio lost it), ``bad_crc`` (binary-v1: a wrong CRC; text: a broken separator) and
``unplug_after`` (half a frame, then the port closes). Like a real unit, the emulator does not
wait for a reader: bytes nobody reads are lost once the pty's buffer is full (socket: when no
client is connected, or its send buffer is full).
"""

from __future__ import annotations

import errno
import functools
import math
import os
import select
import socket
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..sensors import SensorDescription
from ..simulate import SCENARIOS, SimulationConfig, Simulator
from .protocols import PROTOCOL_INFO, Encoder, check_protocol, make_encoder, sensor_for_protocol

DRAIN_TIMEOUT_S = 1.0  # at the end, wait this long for a reader to take what was sent
ID_INTERVAL_S = 0.5    # the unit repeats its identification this often
TRANSPORTS = ("pty", "socket")
TRANSPORT_ENV = "MAGCAL_EMULATOR_TRANSPORT"
POLL_S = 0.005         # a device model checks for commands this often
LOOPBACK = "127.0.0.1"  # the socket transport serves this address only


@functools.cache
def ptys_available() -> bool:
    """True where pseudo-terminals work (POSIX with the pty/termios modules and a usable
    /dev/ptmx); False on Windows."""
    if os.name != "posix" or not hasattr(os, "openpty"):
        return False
    try:
        import pty  # noqa: F401
        import termios  # noqa: F401
        import tty  # noqa: F401
        master, slave = os.openpty()
    except (ImportError, OSError):
        return False
    os.close(master)
    os.close(slave)
    return True


def default_transport() -> str:
    """``$MAGCAL_EMULATOR_TRANSPORT`` when set, else ``pty`` where ptys work, else ``socket``."""
    forced = os.environ.get(TRANSPORT_ENV, "").strip().lower()
    if forced:
        check_transport(forced, f"${TRANSPORT_ENV}")
        return forced
    return "pty" if ptys_available() else "socket"


def check_transport(transport: str, source: str = "--transport") -> None:
    if transport not in TRANSPORTS:
        raise InputError(f"{source} {transport!r} is not a transport: use pty or socket")
    if transport == "pty" and not ptys_available():
        raise InputError(f"{source} pty: this system has no pseudo-terminals; use the socket "
                         "transport (socket://127.0.0.1:PORT)")


def unit_config(seed: int, base: SimulationConfig | None = None) -> SimulationConfig:
    """The simulated unit of ``seed``: the paper's unit for seed 0, else its own unit.

    Drawn per seed: magnetometer sensitivity (x0.8..1.2 per axis), offset (within +-6 field
    magnitudes per axis), misalignment (Z-Y-Z angles within +-3 deg), gyro bias (+-0.3 deg/s),
    heading (0..360 deg), lever arm, the still period (2..4 s) and the motion's length
    (50..70 s), which retimes every phase. The lab's field (dip) is shared by all units.
    """
    base = base or SCENARIOS["paper"]
    if seed == 0:
        return base
    rng = np.random.default_rng([seed, 2])
    sensitivity = np.asarray(base.mag_sensitivity) * rng.uniform(0.8, 1.2, 3)
    offset = rng.uniform(-6, 6, 3) * float(np.mean(sensitivity))
    lever = (*rng.uniform(-0.05, 0.05, 2), -rng.uniform(0.1, 0.4))
    return base.with_overrides(
        mag_sensitivity=tuple(sensitivity.round(1)), mag_offset=tuple(offset.round(1)),
        mag_alignment_zyz_deg=tuple(rng.uniform(-3, 3, 3).round(2)),
        gyro_bias_deg_s=tuple(rng.uniform(-0.3, 0.3, 3).round(3)),
        heading_deg=float(rng.uniform(0, 360)), lever_arm_m=tuple(np.round(lever, 3)),
        still_s=float(rng.uniform(2, 4)), duration_s=float(rng.uniform(50, 70)))


def simulation_config(sensor: SensorDescription, rate_hz: float,
                      seed: int = 0) -> SimulationConfig:
    """The simulated unit of ``seed`` (:func:`unit_config`), quantised like ``sensor``.

    The simulator models the paper's unit (magnetometer in counts). For a unit that reports a
    field unit (e.g. uT) the magnetometer's sensitivity and offset are rescaled to the
    description's nominal sensitivity, keeping the same relative imperfections; a description
    with ``emulated_mag_residual`` (a unit calibrated in the factory, e.g. the MTi's field in
    a.u. near 1) keeps that fraction of them (sensitivity spread and offset).
    """
    paper = unit_config(seed)
    config = paper.with_overrides(rate_hz=rate_hz, gyro_lsb_per_deg_s=sensor.gyro_lsb_per_deg_s,
                                  acc_lsb_per_g=sensor.accel_lsb_per_g)
    if sensor.mag_unit == "counts":
        return config
    nominal = SCENARIOS["paper"].mag_sensitivity  # the same scale for every seed
    scale = float(np.mean(sensor.nominal_sensitivity)) / float(np.mean(nominal))
    sensitivity, offset = scale * np.asarray(paper.mag_sensitivity), \
        scale * np.asarray(paper.mag_offset)
    residual = sensor.extra.get("emulated_mag_residual")
    if residual is not None:  # a factory-calibrated field (MTi): the imperfections shrunk
        mean = float(np.mean(sensor.nominal_sensitivity))
        sensitivity = mean + float(residual) * (sensitivity - np.mean(sensitivity))
        offset = float(residual) * offset
    return config.with_overrides(
        mag_sensitivity=tuple(sensitivity), mag_offset=tuple(offset + sensor.nominal_offset),
        mag_quantise=False)  # the encoder quantises to the wire's resolution


class SampleSource:
    """The simulated unit's samples, in order, independent of how many are taken at a time.

    The simulator draws noise in call order, so samples are made in fixed blocks of one
    second: the stream is the same whatever the sending pace (tests regenerate it). The motion
    repeats every ``duration_s`` of the simulation for an endless stream.
    """

    FIELDS = ("gyr", "acc", "mag")

    def __init__(self, sensor: SensorDescription, rate_hz: float, seed: int = 0,
                 motion_seconds: float | None = None):
        self.rate_hz = rate_hz
        config = simulation_config(sensor, rate_hz, seed).with_overrides(
            duration_s=motion_seconds)
        self._simulator = Simulator(config, seed)
        self.truth = self._simulator.truth  # the calibration this unit's stream follows
        self._period = config.duration_s
        self._block = max(1, int(round(rate_hz)))
        self._made = 0  # samples generated so far
        self._pending = np.empty((0, 10))  # time + gyr, acc, mag, not yet taken

    def take(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The next ``n`` samples: time (s), gyr, acc, mag."""
        while len(self._pending) < n:
            t = np.arange(self._made, self._made + self._block) / self.rate_hz
            s = self._simulator.sample(t % self._period)
            block = np.column_stack([t, *(s[k] for k in self.FIELDS)])
            self._pending = np.vstack([self._pending, block])
            self._made += self._block
        out, self._pending = self._pending[:n], self._pending[n:]
        return out[:, 0], out[:, 1:4], out[:, 4:7], out[:, 7:10]


@dataclass
class EmulatorStats:
    sent: int = 0           # frames written (corrupted ones included)
    dropped: int = 0        # frames skipped on purpose
    corrupted: int = 0      # frames sent with a bad CRC / broken separator
    garbage_bursts: int = 0
    garbage_bytes: int = 0
    lost_bytes: int = 0     # not written: the port's buffer was full, or no client (socket)
    id_frames: int = 0      # identification frames or lines sent
    replies: int = 0        # answers to commands (device models)


class EmulatedUnit:
    """A simulated unit streaming on a port; use as a context manager or start/stop.

    ``port`` is the path or URL to open (the symlink ``link`` when given, pty only).
    ``transport`` is ``pty`` or ``socket`` (default: :func:`default_transport`); ``tcp_port``
    the socket transport's port (default: a free one). ``unit_id`` is what the unit says it is
    (default ``SIM-<seed>``; ``""``: it does not identify itself). ``motion_seconds`` is the
    length of the simulated calibration motion (the seed's, see :func:`unit_config`),
    repeated. ``seconds`` ends the stream cleanly, ``unplug_after`` ends it in the middle of a
    frame; either closes the port, as pulling the cable does. ``log_send_times`` keeps
    ``(sample_index, time.monotonic())`` per good frame sent (not dropped, not corrupted) in
    :attr:`send_log` (for latency measurements and exact accounting; a device model's index
    restarts when it starts streaming again).

    Thread-safety: :meth:`start`, :meth:`stop` and :meth:`wait` may be called from any thread;
    :attr:`stats` and :attr:`send_log` are written by the streaming thread only.
    """

    def __init__(self, protocol: str = "binary-v1", rate_hz: float | None = None,
                 sensor: SensorDescription | None = None, *, seconds: float | None = None,
                 garbage: float = 0.0, drop: float = 0.0, bad_crc: float = 0.0,
                 unplug_after: float | None = None, seed: int = 0,
                 link: str | os.PathLike | None = None, motion_seconds: float | None = None,
                 log_send_times: bool = False, time_scale: float = 1.0,
                 encoder: Encoder | None = None, unit_id: str | None = None,
                 transport: str | None = None, tcp_port: int = 0,
                 device_options: dict | None = None):
        check_protocol(protocol)
        self.sensor = sensor or sensor_for_protocol(protocol)
        self.protocol = protocol
        model = PROTOCOL_INFO[protocol].device
        self.device = model(rate_hz=rate_hz, seed=seed, **(device_options or {})) \
            if model and not encoder else None
        self.rate_hz = float(self.device.rate_hz if self.device else
                             rate_hz or self.sensor.rate_hz)
        for name, value in (("garbage", garbage), ("drop", drop), ("bad-crc", bad_crc)):
            if not 0.0 <= value <= 1.0:
                raise InputError(f"--{name} {value} is not a fraction: use a value from 0 to 1")
        if self.rate_hz <= 0 or time_scale <= 0:
            raise InputError(f"rate {self.rate_hz} Hz (time scale {time_scale}) is not positive: "
                             "use e.g. --rate 100")
        self.transport = transport or default_transport()
        check_transport(self.transport)
        if link and self.transport != "pty":
            raise InputError("--link needs the pty transport: the socket transport's port is "
                             "a URL (socket://127.0.0.1:PORT)")
        self.time_scale = time_scale
        self.send_rate_hz = self.rate_hz * time_scale
        if self.device:  # the model says who it is when asked (e.g. the MTi's DeviceID)
            self.unit_id = getattr(self.device, "unit_id", "")
            self.encoder, self._identification = None, b""
        else:
            self.unit_id = _checked_unit_id(f"SIM-{seed:04d}" if unit_id is None else unit_id)
            self.encoder = encoder or make_encoder(protocol, self.sensor)
            self.device = _StreamingDevice(self.encoder, self.rate_hz)
            self._identification = (self.encoder.identify({"unit_id": self.unit_id})
                                    if self.unit_id else b"")
        self.faults = {"garbage": garbage, "drop": drop, "bad_crc": bad_crc}
        self.seconds, self.unplug_after = seconds, unplug_after
        self.stats = EmulatorStats()
        self.send_log: list[tuple[int, float]] | None = [] if log_send_times else None
        self.motion_seconds = motion_seconds
        self.source = SampleSource(self.sensor, self.rate_hz, seed, motion_seconds)
        self.seed = seed
        self._rng = np.random.default_rng([seed, 1])
        self._stop = threading.Event()
        self._streaming = threading.Event()
        self._thread: threading.Thread | None = None
        self._link = (_PtyLink(Path(link) if link else None) if self.transport == "pty"
                      else _SocketLink(tcp_port, greeting=self._identification))
        self._next_id = 0.0
        self._field_every, self._frame_index = 1, 0
        self.port = ""

    @property
    def truth(self):
        """The calibration truth of this unit's stream (:class:`magcal.simulate.Truth`)."""
        return self.source.truth

    # -- life cycle -------------------------------------------------------------------------
    def start(self, paused: bool = False) -> EmulatedUnit:
        """Open the port and start streaming (``paused``: only once :meth:`resume` is called,
        e.g. when a reader has opened the port, so that it sees the stream from sample 0)."""
        self.port = self._link.open()
        self._thread = threading.Thread(target=self._run, name=f"emulated-unit {self.port}",
                                        daemon=True)
        if not paused:
            self.resume()
        self._thread.start()
        return self

    def resume(self) -> None:
        self._streaming.set()

    def stop(self, timeout: float = 2.0) -> None:
        """Stop streaming and close the port (the reader sees a disconnect)."""
        self._stop.set()
        if self._thread:
            self._thread.join(timeout)

    def wait(self, timeout: float | None = None) -> bool:
        """Wait for the stream to end (``seconds`` / ``unplug_after``); True when it has."""
        if self._thread:
            self._thread.join(timeout)
        return not (self._thread and self._thread.is_alive())

    @property
    def running(self) -> bool:
        return bool(self._thread and self._thread.is_alive())

    def __enter__(self) -> EmulatedUnit:
        return self.start() if not self._thread else self

    def __exit__(self, *exc) -> None:
        self.stop()

    # -- streaming --------------------------------------------------------------------------
    def _run(self) -> None:
        end = min(s for s in (self.seconds, self.unplug_after, float("inf")) if s is not None)
        answers = not isinstance(self.device, _StreamingDevice)
        try:
            while not (self._streaming.wait(0.1) or self._stop.is_set()):
                pass
            start, epoch, sent_index, last_index = time.monotonic(), None, 0, math.inf
            while not self._stop.is_set():
                elapsed = time.monotonic() - start
                if answers:
                    self._answer(self._link.read())
                if not self.device.streaming:
                    epoch = None
                    if elapsed >= end:
                        break
                    self._stop.wait(POLL_S)
                    continue
                if epoch is None:  # streaming (again): from frame 0 of the configured rate
                    epoch, sent_index = elapsed, 0
                    self._follow_rate()
                    last_index = (math.ceil((end - epoch) * self.send_rate_hz - 1e-9)
                                  if math.isfinite(end) else math.inf)  # 1.2 s x 250 Hz: 300
                if sent_index >= last_index:
                    break
                due = min(int((elapsed - epoch) * self.send_rate_hz) + 1, last_index)
                if due > sent_index:
                    self._send(self._frames(due - sent_index), sent_index, elapsed)
                    sent_index = due
                ahead = epoch + sent_index / self.send_rate_hz - (time.monotonic() - start)
                self._stop.wait(max(0.0, min(ahead, POLL_S) if answers else ahead))
            if end == self.unplug_after and not self._stop.is_set():
                half = self._frames(1)[0]
                self._write(half[:len(half) // 2])
            self._link.drain(DRAIN_TIMEOUT_S)
        finally:
            self._link.close()

    def _answer(self, data: bytes) -> None:
        if data:
            reply = self.device.receive(data)
            if reply:
                self._write(reply)
                self.stats.replies += 1

    def _follow_rate(self) -> None:
        """The client may have configured another rate: the simulated motion restarts at it."""
        if self.device.rate_hz != self.rate_hz:
            self.rate_hz = float(self.device.rate_hz)
            self.send_rate_hz = self.rate_hz * self.time_scale
            self.source = SampleSource(self.sensor, self.rate_hz, self.seed, self.motion_seconds)
        self._field_every = _field_every(self.rate_hz, getattr(self.device, "mag_rate_hz", None))
        self._frame_index = 0

    def _frames(self, n: int) -> list[bytes]:
        time_s, gyr, acc, mag = self.source.take(n)
        if self._field_every != 1:  # a lower-rate field: NaN between its samples
            index = self._frame_index + np.arange(n)
            mag = np.where((index % self._field_every == 0)[:, None] if self._field_every
                           else False, mag, np.nan)
        self._frame_index += n
        return self.device.frames(time_s, gyr, acc, mag)

    def _send(self, frames: list[bytes], first_index: int, elapsed: float) -> None:
        draws = self._rng.random((len(frames), 3))
        out, kept, corrupted_before = [], [], self.stats.corrupted
        if self._identification and elapsed >= self._next_id:
            out.append(self._identification)
            self.stats.id_frames += 1
            self._next_id = elapsed + ID_INTERVAL_S
        for index, frame, (u_garbage, u_drop, u_bad) in zip(
                range(first_index, first_index + len(frames)), frames, draws, strict=False):
            if u_garbage < self.faults["garbage"]:
                junk = self.device.garbage(self._rng) if hasattr(self.device, "garbage") \
                    else _random_bytes(self._rng)
                out.append(junk)
                self.stats.garbage_bursts += 1
                self.stats.garbage_bytes += len(junk)
            if u_drop < self.faults["drop"]:
                self.stats.dropped += 1
                continue
            out.append(frame)
            if u_bad < self.faults["bad_crc"]:
                out[-1] = getattr(self.device, "corrupt", _corrupt_last_byte)(frame)
                self.stats.corrupted += 1
            else:
                kept.append(index)
        corrupted = self.stats.corrupted - corrupted_before
        if self._write(b"".join(out)):
            self.stats.sent += len(kept) + corrupted
            if self.send_log is not None:
                now = time.monotonic()
                self.send_log.extend((index, now) for index in kept)

    def _write(self, data: bytes) -> bool:
        """Write without blocking; True when everything was written."""
        written = self._link.write(data)
        self.stats.lost_bytes += len(data) - written
        return written == len(data)


class _StreamingDevice:
    """A unit that streams from power-up and ignores what it is sent (the encoder's
    protocols): the device-model interface around an Encoder."""

    streaming = True

    def __init__(self, encoder: Encoder, rate_hz: float):
        self.encoder, self.rate_hz = encoder, rate_hz
        self.corrupt, self.garbage = encoder.corrupt, encoder.garbage

    def receive(self, data: bytes) -> bytes:
        return b""

    def frames(self, time_s, gyr, acc, mag) -> list[bytes]:
        return self.encoder.encode(time_s, gyr, acc, mag)


def _field_every(rate_hz: float, mag_rate_hz: float | None) -> int:
    """Every how many frames the field is sampled (1: every frame; 0: never)."""
    if mag_rate_hz is None or mag_rate_hz >= rate_hz:
        return 1
    return max(1, round(rate_hz / mag_rate_hz)) if mag_rate_hz > 0 else 0


def _random_bytes(rng: np.random.Generator) -> bytes:
    return rng.integers(0, 256, rng.integers(1, 40), dtype=np.uint8).tobytes()


def _corrupt_last_byte(frame: bytes) -> bytes:
    return frame[:-1] + bytes([frame[-1] ^ 0x5A])


def _checked_unit_id(unit_id: str) -> str:
    if unit_id and not (len(unit_id) <= 48 and unit_id.isprintable() and ";" not in unit_id
                        and unit_id.strip() == unit_id):
        raise InputError(f"--unit-id {unit_id!r}: use at most 48 printable characters, no ';' "
                         "and no leading or trailing space")
    return unit_id


class _PtyLink:
    """A pseudo-terminal: the emulator writes the master side, clients open the slave's path."""

    def __init__(self, link: Path | None):
        self.link = link
        self._master = self._slave = -1

    def open(self) -> str:
        import tty
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no CR/LF translation before a client sets its mode
        os.set_blocking(self._master, False)
        port = os.ttyname(self._slave)
        if self.link:
            try:
                self._make_link(port)
            except InputError:
                self.close()
                raise
            port = str(self.link)
        return port

    def write(self, data: bytes) -> int:
        view, written = memoryview(data), 0
        while written < len(data):
            try:
                written += os.write(self._master, view[written:])
            except BlockingIOError:
                break
        return written

    def read(self) -> bytes:
        """What the client wrote (non-blocking)."""
        try:
            return os.read(self._master, 4096)
        except (BlockingIOError, OSError):
            return b""

    def drain(self, timeout: float) -> None:
        """Give a reader the chance to take the bytes still in the pty before it closes.

        The kernel moves written bytes to the reader's queue asynchronously, so an empty
        queue only counts once it has stayed empty for a few polls.
        """
        deadline, empty_polls = time.monotonic() + timeout, 0
        while time.monotonic() < deadline and empty_polls < 5:
            time.sleep(0.01)
            empty_polls = empty_polls + 1 if _queued_bytes(self._slave) == 0 else 0

    def close(self) -> None:
        if self.link and self.link.is_symlink() and self._master >= 0:
            self.link.unlink()
        for fd in (self._master, self._slave):
            if fd >= 0:
                os.close(fd)
        self._master = self._slave = -1

    def _make_link(self, port: str) -> None:
        if self.link.is_symlink():
            self.link.unlink()
        elif self.link.exists():
            raise InputError(f"--link {self.link} exists and is not a symlink: choose another path")
        self.link.symlink_to(port)


class _SocketLink:
    """A TCP server on the loopback address; one client at a time, accepted as it comes and
    greeted with ``greeting`` (the unit's identification) before anything else."""

    def __init__(self, tcp_port: int = 0, greeting: bytes = b""):
        if not 0 <= int(tcp_port) <= 65535:
            raise InputError(f"--tcp-port {tcp_port} is not a TCP port: use 1..65535 or 0 "
                             "(any free port)")
        self.tcp_port = int(tcp_port)
        self.greeting = greeting
        self._server: socket.socket | None = None
        self._client: socket.socket | None = None

    def open(self) -> str:
        try:
            self._server = socket.create_server((LOOPBACK, self.tcp_port))
        except OSError as exc:
            raise InputError(f"cannot serve on {LOOPBACK}:{self.tcp_port} ({exc.strerror or exc})"
                             ": choose another --tcp-port, or 0 for any free port") from None
        self._server.setblocking(False)
        return f"socket://{LOOPBACK}:{self._server.getsockname()[1]}"

    def write(self, data: bytes) -> int:
        client = self._client or self._accept()
        written = 0
        while client and written < len(data):
            try:
                written += client.send(data[written:])
            except BlockingIOError:
                break
            except OSError:  # the client went away: wait for the next one
                self._drop_client()
                break
        return written

    def read(self) -> bytes:
        """What the client wrote (non-blocking); b"" also when it hung up (then dropped)."""
        client = self._client or self._accept()
        if not client:
            return b""
        try:
            data = client.recv(4096)
        except BlockingIOError:
            return b""
        except OSError:
            data = b""
        if not data:
            self._drop_client()
        return data

    def _accept(self) -> socket.socket | None:
        try:
            client, _ = self._server.accept()
        except (BlockingIOError, OSError):
            return None
        client.setblocking(False)
        client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        try:
            client.send(self.greeting)  # a few bytes into an empty send buffer
        except OSError:
            client.close()
            return None
        self._client = client
        return client

    def drain(self, timeout: float) -> None:
        """Send what is queued, then wait (up to ``timeout``) for the client to hang up."""
        client = self._client
        if not client:
            return
        try:
            client.shutdown(socket.SHUT_WR)  # the client reads everything, then end of stream
            deadline = time.monotonic() + timeout
            while (left := deadline - time.monotonic()) > 0:
                if select.select([client], [], [], left)[0] and not client.recv(4096):
                    break
        except OSError:
            pass

    def close(self) -> None:
        self._drop_client()
        if self._server:
            self._server.close()
            self._server = None

    def _drop_client(self) -> None:
        if self._client:
            self._client.close()
            self._client = None


def _queued_bytes(fd: int) -> int:
    import fcntl
    import termios
    try:
        raw = fcntl.ioctl(fd, termios.FIONREAD, b"\0\0\0\0")
    except OSError as exc:
        if exc.errno in (errno.EIO, errno.EBADF):
            return 0
        raise
    return int.from_bytes(raw, "little")
