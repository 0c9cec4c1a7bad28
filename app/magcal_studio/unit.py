"""The connected sensor unit, seen from the GUI thread.

:class:`UnitController` owns one :class:`magcal.device.acquisition.Acquisition` (whose reader
thread alone touches the port) and polls it on a timer: device events become Qt signals, and
new samples are appended to the session being recorded. Nothing here blocks: the port is
opened on a worker thread (a Bluetooth rfcomm port can take seconds), the acquisition's other
public calls return within a read timeout, and a unit with a connect handshake (an MTi, a
Shimmer3) is asked by the acquisition's reader thread, never by the GUI thread: ``connected``
comes once it answered, ``disconnected`` with the acquisition's message when it did not.

Protocols are shown by device name (:data:`magcal.device.PROTOCOL_LABELS`), with the baud rate
where the unit needs it (the units asked over a serial line; a lab unit's USB serial port
ignores it).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
from PySide6.QtCore import QObject, QTimer, Signal

from magcal.device import (
    PROTOCOL_INFO,
    PROTOCOL_LABELS,
    PROTOCOLS,
    Acquisition,
    AcquisitionStats,
    Samples,
    sensor_for_protocol,
)
from magcal.errors import InputError
from magcal.recording import Recording
from magcal.sensors import SensorDescription

from . import tasks
from .workers import JobRunner

log = logging.getLogger("magcal_studio")
SIMULATED = "simulated"  # the port id of the built-in simulated unit
POLL_MS = 30


def protocol_text(protocol: str) -> str:
    """"Xsens / Movella MTi (Xbus, MTData2), 115200 baud": the name people know the unit by,
    and the baud rate where it matters (units with a connect handshake)."""
    info = PROTOCOL_INFO[protocol]
    baud = f", {info.baudrate} baud" if info.handshake else ""
    return f"{PROTOCOL_LABELS[protocol]}{baud}"


def protocol_choices() -> list[tuple[str, str]]:
    """(protocol, text) for every protocol field."""
    return [(protocol, protocol_text(protocol)) for protocol in PROTOCOLS]


def open_unit(port: str, protocol: str, sensor: SensorDescription | None = None
              ) -> Acquisition:
    """The acquisition of a real unit on ``port`` (not started), at its protocol's baud rate."""
    return Acquisition(port, protocol, sensor)


class SessionBuffer:
    """Every sample since :meth:`start`, in memory (the streamed file holds them on disk)."""

    def __init__(self):
        self._blocks: list[Samples] = []
        self.samples = 0

    def start(self) -> None:
        self._blocks, self.samples = [], 0

    def append(self, block: Samples) -> None:
        if len(block):
            self._blocks.append(block)
            self.samples += len(block)

    def recording(self) -> Recording:
        if not self._blocks:
            return Recording(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)))
        parts = [np.concatenate([getattr(b, name) for b in self._blocks])
                 for name in ("time", "gyr", "acc", "mag")]
        self._blocks = [Samples(*parts, np.zeros(len(parts[0])))]  # keep one block
        return Recording(*parts)


class UnitController(QObject):
    """Connect / disconnect a unit, relay its events, record sessions."""

    connected = Signal(str)       # message
    disconnected = Signal(str)    # message naming the cause and the remedy
    stopped = Signal()
    error = Signal(str)
    open_failed = Signal(str)     # the port could not be opened: the one-line message
    handshake = Signal(str)       # a step of the unit's connect handshake (it answered...)

    def __init__(self, parent: QObject | None = None, *, time_scale: float = 1.0,
                 simulated_rate_hz: float | None = None, unit_options: dict | None = None):
        """``time_scale``, ``simulated_rate_hz`` (default: the description's rate) and
        ``unit_options`` (EmulatedUnit's: seed, unplug_after...) shape the simulated unit."""
        super().__init__(parent)
        self.time_scale = time_scale
        self.simulated_rate_hz = simulated_rate_hz
        self.unit_options = dict(unit_options or {})
        self.acquisition: Acquisition | None = None
        self.session = SessionBuffer()
        self.recording_path: Path | None = None  # while recording
        self.last_recording: Path | None = None   # the latest recording, kept after it ends
        self.port = ""
        self._answered = False   # the unit answered its handshake (or has none)
        self._pending: tuple[Path, dict] | None = None  # a recording to open once it has
        self._opening = None     # the job opening the port
        self._jobs = JobRunner(self)
        self._timer = QTimer(self, interval=POLL_MS, timeout=self._poll)

    # -- connection ---------------------------------------------------------------------------
    @property
    def is_connected(self) -> bool:
        return bool(self.acquisition and self.acquisition.running)

    @property
    def is_simulated(self) -> bool:
        return self.port == SIMULATED

    @property
    def sensor(self) -> SensorDescription | None:
        return self.acquisition.sensor if self.acquisition else None

    @property
    def is_connecting(self) -> bool:
        """The port is being opened (on a worker thread)."""
        return self._opening is not None

    def connect_unit(self, port: str, protocol: str, sensor: SensorDescription | None) -> None:
        """Open ``port`` (or the simulated unit) on a worker thread and return at once:
        ``connected`` follows once the unit streams (or answered its handshake),
        ``open_failed`` with the one-line message when the port cannot be opened."""
        self.disconnect_unit()
        make = ((lambda: self._simulated(protocol, sensor)) if port == SIMULATED else
                (lambda: open_unit(port, protocol, sensor)))
        self.port, self._answered, self._pending = port, False, None
        # the signals are queued to this (GUI) thread: ``job`` is bound before they arrive
        job = self._jobs.start(tasks.start_acquisition, make,
                               on={"finished": lambda acq: self._opened(job, acq),
                                   "failed": lambda message: self._open_failed(job, message)})
        self._opening = job

    def _opened(self, job, acquisition: Acquisition) -> None:
        if job is not self._opening:  # given up (disconnected) while the port opened
            acquisition.stop()
            return
        self._opening, self.acquisition = None, acquisition
        self._answered = not PROTOCOL_INFO[acquisition.protocol].handshake  # it just streams
        if self._pending and self._answered:  # a recording asked for while the port opened
            self._drain()
            self.acquisition.record_to(*self._pending)
            self._pending = None
        self._timer.start()

    def _open_failed(self, job, message: str) -> None:
        if job is not self._opening:
            return
        self._opening, self.recording_path, self._pending = None, None, None
        self.open_failed.emit(message)

    def _simulated(self, protocol: str, sensor: SensorDescription | None) -> Acquisition:
        """The emulated unit on a pty. With ``time_scale`` k it sends k times its rate while
        its samples keep their own clock: the motion runs k times faster (tests, demos). It
        says it is SIM-0001 (a device model, e.g. an MTi, gives its own id)."""
        sensor = sensor or sensor_for_protocol(protocol)
        options = {"unit_id": "SIM-0001", **self.unit_options}
        return Acquisition.simulated(protocol, self.simulated_rate_hz or sensor.rate_hz,
                                     sensor=sensor, time_scale=self.time_scale, **options)

    def restart_simulated(self) -> None:
        """The simulated athlete follows the instructions: its scripted motion (which starts
        still) begins again now."""
        if self.is_simulated and self.acquisition:  # its motion starts once its port opened
            self.connect_unit(SIMULATED, self.acquisition.protocol, self.acquisition.sensor)

    def disconnect_unit(self) -> None:
        if self._opening:  # its worker stops the acquisition once the port has opened
            self._opening.cancel()
            self._opening = None
        self.stop_recording()
        if self.acquisition:
            self.acquisition.stop()
            self._poll()  # deliver the final events
        self._timer.stop()
        self.acquisition = None

    # -- data ---------------------------------------------------------------------------------
    def latest(self, seconds: float) -> Samples | None:
        """The latest ``seconds`` of samples for display (does not consume them)."""
        if not self.acquisition:
            return None
        return self.acquisition.buffer.latest(int(seconds * self.acquisition.rate_hz))

    @property
    def arrival_rate_hz(self) -> float:
        """The rate samples should arrive at (the simulated unit's is time-scaled)."""
        if not self.acquisition:
            return 0.0
        scale = self.time_scale if self.is_simulated else 1.0
        return self.acquisition.rate_hz * scale

    def stats(self) -> AcquisitionStats:
        return self.acquisition.stats if self.acquisition else AcquisitionStats()

    def start_recording(self, path: Path, meta: dict) -> None:
        """Stream every sample from now on to ``path`` and keep them in :attr:`session`."""
        if not self.acquisition and not self._opening:
            raise InputError("no sensor unit connected: connect one on the Connect page first")
        self._drain()  # what arrived before belongs to no session
        if self._answered:
            self.acquisition.record_to(path, meta)
        else:  # opened once it answered: its handshake's metadata (model, id...) in the file
            self._pending = (Path(path), meta)
        self.recording_path = self.last_recording = Path(path)
        self.session.start()
        log.info("recording to %s", path)

    def stop_recording(self) -> None:
        self._pending = None  # never answered: nothing was recorded
        if self.acquisition and self.recording_path:
            self._drain()
            self.acquisition.stop_recording()
            log.info("recording stopped: %d samples in %s", self.session.samples,
                     self.recording_path)
        self.recording_path = None

    @property
    def recording_active(self) -> bool:
        return self.recording_path is not None

    def _drain(self) -> None:
        if not self.acquisition:
            return
        block = self.acquisition.buffer.drain()
        if self.recording_path and not self._pending:  # the session holds what the file does
            self.session.append(block)

    def _poll(self) -> None:
        if not self.acquisition:
            return
        self._drain()
        while not self.acquisition.events.empty():
            event = self.acquisition.events.get_nowait()
            log.info("unit %s: %s", event.kind, event.message)
            if event.kind == "connected":
                self._answered = True
                if self._pending and self.recording_path:
                    self.acquisition.record_to(*self._pending)
                self._pending = None
                self.connected.emit(event.message)
            elif event.kind in ("disconnected", "failed"):  # gone, or no answer to the handshake
                self.recording_path = None  # the writer closed the file with everything in it
                self.disconnected.emit(event.message)
            elif event.kind == "handshake":
                self.handshake.emit(event.message)
            elif event.kind == "stopped":
                self.stopped.emit()
            else:
                self.error.emit(event.message)
