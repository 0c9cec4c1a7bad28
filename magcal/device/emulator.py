"""A simulated sensor unit on a real pseudo-terminal.

:class:`EmulatedUnit` opens a pty (raw mode: no echo, no CR/LF translation), and a thread
streams :class:`magcal.simulate.Simulator` samples through the pty's master side, encoded in one
of the wire protocols, at a fixed rate. Any serial client (pyserial, ``magcal record``, the
GUI's port list) opens :attr:`EmulatedUnit.port` like a USB-serial adapter, so everything
downstream runs the real tty stack.

Faults, each drawn per frame from a seeded generator: ``garbage`` (a burst of line noise before
the frame), ``drop`` (the frame is not sent; binary-v1's ``seq`` still advances, as on a unit
whose radio lost it), ``bad_crc`` (binary-v1: a wrong CRC; text: a broken separator) and
``unplug_after`` (half a frame, then the port closes). Like a real unit, the emulator does not
wait for a reader: bytes nobody reads are lost once the pty's buffer is full.
"""

from __future__ import annotations

import errno
import fcntl
import math
import os
import pty
import termios
import threading
import time
import tty
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..sensors import SensorDescription
from ..simulate import SCENARIOS, SimulationConfig, Simulator
from .protocols import Encoder, make_encoder, sensor_for_protocol

DRAIN_TIMEOUT_S = 1.0  # at the end, wait this long for a reader to take what was sent


def simulation_config(sensor: SensorDescription, rate_hz: float) -> SimulationConfig:
    """The paper's simulated unit, quantised like ``sensor``.

    The simulator models the paper's unit (magnetometer in counts). For a unit that reports a
    field unit (e.g. uT) the magnetometer's sensitivity and offset are rescaled to the
    description's nominal sensitivity, keeping the same relative imperfections.
    """
    paper = SCENARIOS["paper"]
    config = paper.with_overrides(rate_hz=rate_hz, gyro_lsb_per_deg_s=sensor.gyro_lsb_per_deg_s,
                                  acc_lsb_per_g=sensor.accel_lsb_per_g)
    if sensor.mag_unit == "counts":
        return config
    scale = float(np.mean(sensor.nominal_sensitivity)) / float(np.mean(paper.mag_sensitivity))
    return config.with_overrides(
        mag_sensitivity=tuple(scale * np.asarray(paper.mag_sensitivity)),
        mag_offset=tuple(scale * np.asarray(paper.mag_offset) + sensor.nominal_offset),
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
        config = simulation_config(sensor, rate_hz).with_overrides(duration_s=motion_seconds)
        self._simulator = Simulator(config, seed)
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
    lost_bytes: int = 0     # not written because the pty buffer was full (nobody reading)


class EmulatedUnit:
    """A simulated unit streaming on a pseudo-terminal; use as a context manager or start/stop.

    ``port`` is the path to open (the symlink ``link`` when given). ``motion_seconds`` is the
    length of the simulated calibration motion (60 s), repeated. ``seconds`` ends the stream
    cleanly, ``unplug_after`` ends it in the middle of a frame; either closes the port, as
    pulling the cable does. ``log_send_times`` keeps ``(sample_index, time.monotonic())`` per
    frame in :attr:`send_log` (for latency measurements).

    Thread-safety: :meth:`start`, :meth:`stop` and :meth:`wait` may be called from any thread;
    :attr:`stats` and :attr:`send_log` are written by the streaming thread only.
    """

    def __init__(self, protocol: str = "binary-v1", rate_hz: float | None = None,
                 sensor: SensorDescription | None = None, *, seconds: float | None = None,
                 garbage: float = 0.0, drop: float = 0.0, bad_crc: float = 0.0,
                 unplug_after: float | None = None, seed: int = 0,
                 link: str | os.PathLike | None = None, motion_seconds: float | None = None,
                 log_send_times: bool = False, time_scale: float = 1.0,
                 encoder: Encoder | None = None):
        self.sensor = sensor or sensor_for_protocol(protocol)
        self.protocol = protocol
        self.rate_hz = float(rate_hz or self.sensor.rate_hz)
        for name, value in (("garbage", garbage), ("drop", drop), ("bad-crc", bad_crc)):
            if not 0.0 <= value <= 1.0:
                raise InputError(f"--{name} {value} is not a fraction: use a value from 0 to 1")
        if self.rate_hz <= 0 or time_scale <= 0:
            raise InputError(f"rate {self.rate_hz} Hz (time scale {time_scale}) is not positive: "
                             "use e.g. --rate 100")
        self.send_rate_hz = self.rate_hz * time_scale
        self.encoder = encoder or make_encoder(protocol, self.sensor)
        self.faults = {"garbage": garbage, "drop": drop, "bad_crc": bad_crc}
        self.seconds, self.unplug_after = seconds, unplug_after
        self.link = Path(link) if link else None
        self.stats = EmulatorStats()
        self.send_log: list[tuple[int, float]] | None = [] if log_send_times else None
        self.source = SampleSource(self.sensor, self.rate_hz, seed, motion_seconds)
        self._rng = np.random.default_rng([seed, 1])
        self._stop = threading.Event()
        self._streaming = threading.Event()
        self._thread: threading.Thread | None = None
        self._master = self._slave = -1
        self.port = ""

    # -- life cycle -------------------------------------------------------------------------
    def start(self, paused: bool = False) -> "EmulatedUnit":
        """Open the pty and start streaming (``paused``: only once :meth:`resume` is called,
        e.g. when a reader has opened the port, so that it sees the stream from sample 0)."""
        self._master, self._slave = pty.openpty()
        tty.setraw(self._slave)  # no echo, no CR/LF translation before a client sets its mode
        os.set_blocking(self._master, False)
        self.port = os.ttyname(self._slave)
        if self.link:
            self._make_link()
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

    def __enter__(self) -> "EmulatedUnit":
        return self.start() if not self._thread else self

    def __exit__(self, *exc) -> None:
        self.stop()

    def _make_link(self) -> None:
        if self.link.is_symlink():
            self.link.unlink()
        elif self.link.exists():
            raise InputError(f"--link {self.link} exists and is not a symlink: choose another path")
        self.link.symlink_to(self.port)
        self.port = str(self.link)

    def _close(self) -> None:
        if self.link and self.link.is_symlink():
            self.link.unlink()
        for fd in (self._master, self._slave):
            os.close(fd)
        self._master = self._slave = -1

    # -- streaming --------------------------------------------------------------------------
    def _run(self) -> None:
        end = min(s for s in (self.seconds, self.unplug_after, float("inf")) if s is not None)
        try:
            while not (self._streaming.wait(0.1) or self._stop.is_set()):
                pass
            start, sent_index = time.monotonic(), 0
            last_index = math.ceil(end * self.send_rate_hz) if math.isfinite(end) else math.inf
            while not self._stop.is_set():
                elapsed = time.monotonic() - start
                if elapsed >= end:
                    break
                due = min(int(elapsed * self.send_rate_hz) + 1, last_index)
                if due > sent_index:
                    self._send(self._frames(due - sent_index), sent_index)
                    sent_index = due
                ahead = sent_index / self.send_rate_hz - (time.monotonic() - start)
                self._stop.wait(max(0.0, ahead))
            if end == self.unplug_after and not self._stop.is_set():
                half = self._frames(1)[0]
                self._write(half[:len(half) // 2])
            self._drain()
        finally:
            self._close()

    def _frames(self, n: int) -> list[bytes]:
        return self.encoder.encode(*self.source.take(n))

    def _send(self, frames: list[bytes], first_index: int) -> None:
        draws = self._rng.random((len(frames), 3))
        out, kept = [], []
        for index, frame, (u_garbage, u_drop, u_bad) in zip(
                range(first_index, first_index + len(frames)), frames, draws):
            if u_garbage < self.faults["garbage"]:
                junk = self.encoder.garbage(self._rng)
                out.append(junk)
                self.stats.garbage_bursts += 1
                self.stats.garbage_bytes += len(junk)
            if u_drop < self.faults["drop"]:
                self.stats.dropped += 1
                continue
            if u_bad < self.faults["bad_crc"]:
                frame = self.encoder.corrupt(frame)
                self.stats.corrupted += 1
            out.append(frame)
            kept.append(index)
        if self._write(b"".join(out)):
            self.stats.sent += len(kept)
            if self.send_log is not None:
                now = time.monotonic()
                self.send_log.extend((index, now) for index in kept)

    def _write(self, data: bytes) -> bool:
        """Write without blocking; True when everything was written."""
        view = memoryview(data)
        while view:
            try:
                view = view[os.write(self._master, view):]
            except BlockingIOError:
                self.stats.lost_bytes += len(view)
                return False
        return True

    def _drain(self) -> None:
        """Give a reader the chance to take the bytes still in the pty before it closes.

        The kernel moves written bytes to the reader's queue asynchronously, so an empty
        queue only counts once it has stayed empty for a few polls.
        """
        deadline, empty_polls = time.monotonic() + DRAIN_TIMEOUT_S, 0
        while time.monotonic() < deadline and empty_polls < 5:
            time.sleep(0.01)
            empty_polls = empty_polls + 1 if _queued_bytes(self._slave) == 0 else 0


def _queued_bytes(fd: int) -> int:
    try:
        raw = fcntl.ioctl(fd, termios.FIONREAD, b"\0\0\0\0")
    except OSError as exc:
        if exc.errno in (errno.EIO, errno.EBADF):
            return 0
        raise
    return int.from_bytes(raw, "little")
