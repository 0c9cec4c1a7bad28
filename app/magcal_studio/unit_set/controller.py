"""Several connected units, seen from the GUI thread.

:class:`UnitSetController` owns one :class:`magcal.device.acquisition.Acquisition` per unit
(each with its own reader thread: the only code touching that port) and polls them all on one
timer: new samples go to the unit's in-memory session while it records, device events become
the :attr:`UnitSetController.changed` signal. A unit that goes away never stops the others;
its streamed recording is closed with everything it received, and :meth:`UnitSetController.
reconnect` connects it again (it records into a new file while the set records) without
touching the others. Every port is opened on a worker thread (a Bluetooth port can take
seconds), never on the GUI thread. Each unit speaks its own protocol (a set may mix an MTi,
a Shimmer3 and lab units).

Simulated units (port ``simulated``) are emulated units, one per seed, each on its own pty
(or loopback socket where ptys are missing, see :mod:`magcal.device.emulator`).
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from PySide6.QtCore import QObject, QTimer, Signal

from magcal.device import (
    PROTOCOL_INFO,
    Acquisition,
    AcquisitionStats,
    Samples,
    sensor_for_protocol,
)
from magcal.outputs import safe_name
from magcal.unit_set import SetMember

from ..tasks import start_acquisition
from ..unit import SIMULATED, open_unit
from ..workers import Job, JobRunner
from .buffer import LiveBuffer

log = logging.getLogger("magcal_studio")
POLL_MS = 30


def simulated_unit_id(protocol: str, seed: int) -> str:
    """The id a simulated unit of ``protocol`` gives: a device model's own (an emulated MTi's
    DeviceID, drawn from the seed), else the emulator's ``SIM-<seed>``."""
    model = PROTOCOL_INFO[protocol].device
    return getattr(model(seed=seed), "unit_id", "") if model else f"SIM-{seed:04d}"


@dataclass
class LiveUnit:
    """The run-time state of one member: its acquisition and what it recorded."""

    member: SetMember
    protocol: str = "binary-v1"
    seed: int = 0                       # simulated units only
    options: dict = field(default_factory=dict)  # EmulatedUnit options (tests: unplug_after)
    acquisition: Acquisition | None = None
    session: LiveBuffer = field(default_factory=LiveBuffer)
    recording_path: Path | None = None  # the latest recording, kept after it ends
    recording: bool = False
    answered: bool = False              # the unit answered its handshake (or has none)
    pending: tuple | None = None        # (path, meta) of a recording opened once it has
    opening: Job | None = None          # the job opening its port
    state: str = "idle"                 # idle, connecting, connected, disconnected, error
    message: str = ""

    @property
    def simulated(self) -> bool:
        return self.member.port == SIMULATED

    @property
    def connected(self) -> bool:
        return bool(self.acquisition and self.acquisition.running)

    def stats(self) -> AcquisitionStats:
        return self.acquisition.stats if self.acquisition else AcquisitionStats()

    @property
    def losses(self) -> int:
        """Samples lost on the way: seq gaps, CRC errors, malformed frames."""
        s = self.stats()
        return s.dropped + s.crc_errors + s.malformed + s.overruns

    @property
    def said_id(self) -> str:
        """The id the unit gave in its stream when it differs from the listed one (a unit
        strapped on or listed for another segment), else ''."""
        said = self.acquisition.device_info.get("unit_id", "") if self.acquisition else ""
        return said if said and said != self.member.unit_id else ""

    def latest(self, seconds: float) -> Samples | None:
        acq = self.acquisition
        return acq.buffer.latest(int(seconds * acq.rate_hz)) if acq else None


class UnitSetController(QObject):
    changed = Signal(int)   # a unit connected, disconnected or failed (its index)

    def __init__(self, parent: QObject | None = None, *, protocol: str = "binary-v1",
                 time_scale: float = 1.0, simulated_rate_hz: float | None = None):
        super().__init__(parent)
        self.protocol = protocol
        self.time_scale = time_scale
        self.simulated_rate_hz = simulated_rate_hz
        self.units: list[LiveUnit] = []
        self.folder: Path | None = None     # where the set records, while it does
        self.athlete_id = ""
        self._stopping: list[threading.Thread] = []
        self._jobs = JobRunner(self)
        self._timer = QTimer(self, interval=POLL_MS, timeout=self.poll)

    def set_members(self, members: list[SetMember], options: dict[int, dict] | None = None,
                    protocols: list[str] | None = None) -> None:
        """The units of the set (disconnects the previous ones); ``options`` per index go to a
        simulated unit's emulator; ``protocols`` per unit (default: the controller's)."""
        self.disconnect_all()
        options = options or {}
        protocols = protocols or [self.protocol] * len(members)
        self.units = [LiveUnit(m, protocol, seed=i + 1, options=dict(options.get(i, {})))
                      for i, (m, protocol) in enumerate(zip(members, protocols, strict=True))]

    # -- connection ---------------------------------------------------------------------------
    def connect_all(self) -> None:
        """Connect every unit not yet connected, each port opened on a worker thread (a
        Bluetooth port can take seconds): :attr:`changed` says when each is connected, or
        failed (``state`` "error", ``message`` naming the cause)."""
        for index, unit in enumerate(self.units):
            if not unit.connected and not unit.opening:
                self._connect(index, unit)
        self._timer.start()

    def _connect(self, index: int, unit: LiveUnit) -> None:
        """Open the unit's port on a worker; it records once connected while the set records."""
        if unit.simulated:
            sensor = sensor_for_protocol(unit.protocol)
            options = {"seed": unit.seed, "unit_id": unit.member.unit_id, **unit.options}
            rate_hz = self.simulated_rate_hz or sensor.rate_hz

            def make():
                return Acquisition.simulated(unit.protocol, rate_hz, sensor=sensor,
                                             time_scale=self.time_scale, **options)
        else:
            def make():
                return open_unit(unit.member.port, unit.protocol)
        unit.state, unit.message = "connecting", f"opening {unit.member.port}"
        # the signals are queued to this (GUI) thread: ``job`` is bound before they arrive
        job = self._jobs.start(start_acquisition, make,
                               on={"finished": lambda acq: self._opened(index, job, acq),
                                   "failed": lambda message: self._open_failed(index, job,
                                                                               message)})
        unit.opening = job

    def _opened(self, index: int, job, acq: Acquisition) -> None:
        unit = self.units[index] if index < len(self.units) else None
        if unit is None or unit.opening is not job:  # given up while the port opened
            acq.stop()
            return
        unit.opening = None
        unit.acquisition, unit.state, unit.message = acq, "connected", f"reading {acq.port}"
        unit.answered, unit.pending = not PROTOCOL_INFO[unit.protocol].handshake, None
        if self.folder is not None:
            self._record(unit)
        self.changed.emit(index)

    def _open_failed(self, index: int, job, message: str) -> None:
        unit = self.units[index] if index < len(self.units) else None
        if unit is None or unit.opening is not job:
            return
        unit.opening = None
        unit.state, unit.message = "error", message
        self.changed.emit(index)

    def _restart_simulated(self, index: int, unit: LiveUnit) -> None:
        """The simulated athlete follows the instructions: the unit's scripted motion (which
        starts still) begins again now (and records once its port is open)."""
        self._stop_unit(unit)
        self._connect(index, unit)
        self.changed.emit(index)

    def reconnect(self, index: int) -> None:
        """Connect one unit again (cable or power back), the others untouched. While the set
        records, the unit records again, into a new file (the one it wrote is kept) with a
        new live analysis: a calibration needs one unbroken motion."""
        unit = self.units[index]
        self._stop_unit(unit)
        unit.options.pop("unplug_after", None)  # a simulated unit's cable is back in
        self._connect(index, unit)
        self._timer.start()
        self.changed.emit(index)

    def disconnect_all(self) -> None:
        self.poll()  # the samples and events that arrived until now
        self.stop_recording()
        for unit in self.units:
            self._stop_unit(unit)
        self._timer.stop()

    def _stop_unit(self, unit: LiveUnit) -> None:
        """Stop the unit's acquisition in the background: stopping an emulated unit waits
        for its stream to drain (up to a second), which neither the GUI nor the other units
        should wait for. :meth:`wait_stopped` joins them (at exit)."""
        if unit.opening:  # its worker stops the acquisition once the port has opened
            unit.opening.cancel()
            unit.opening = None
            unit.state = "idle"
        acq, unit.acquisition = unit.acquisition, None
        if acq:
            unit.state = "idle"
            stopper = threading.Thread(target=acq.stop, name=f"stop {acq.port}", daemon=True)
            stopper.start()
            self._stopping = [t for t in self._stopping if t.is_alive()] + [stopper]

    def wait_stopped(self, timeout: float = 5.0) -> bool:
        """Wait until every stopped acquisition has closed its port; True when all have."""
        deadline = time.monotonic() + timeout
        for thread in self._stopping:
            thread.join(max(0.0, deadline - time.monotonic()))
        self._stopping = [t for t in self._stopping if t.is_alive()]
        return not self._stopping

    @property
    def gone(self) -> set[int]:
        """Units that were connected and went away (or failed to connect)."""
        return {i for i, u in enumerate(self.units) if u.state in ("disconnected", "error")}

    # -- recording ----------------------------------------------------------------------------
    def start_recording(self, folder: Path, athlete_id: str = "") -> None:
        """Every connected unit streams to ``folder/<unit_id>.csv`` from now on, with its
        unit id, segment and the athlete in the file's metadata lines; a simulated unit starts
        its motion again, just before its recording starts. The segment is written by OpenSim's
        body name (``femur_l``), so that OpenSense places each column on its body."""
        folder.mkdir(parents=True, exist_ok=True)
        self.folder, self.athlete_id = folder, athlete_id
        for index, unit in enumerate(self.units):
            if unit.simulated and unit.acquisition:
                self._restart_simulated(index, unit)  # records once its port is open
            elif unit.connected:
                self._record(unit)
        log.info("recording %d units to %s", sum(u.recording for u in self.units), folder)

    def _record(self, unit: LiveUnit) -> None:
        """Stream the unit to ``<unit_id>.csv`` in the set's folder (``<unit_id>_2.csv``...
        after a reconnect: nothing recorded is overwritten)."""
        member = unit.member
        meta = {"unit_id": member.unit_id, "segment": member.body,  # OpenSim's name
                **({"side": member.side} if member.side else {}),
                **({"athlete_id": self.athlete_id} if self.athlete_id else {})}
        unit.acquisition.buffer.drain()  # what arrived before belongs to no recording
        stem, part = safe_name(member.unit_id), 1
        path = self.folder / f"{stem}.csv"
        while path.exists() or any(u.recording_path == path for u in self.units):
            part += 1
            path = self.folder / f"{stem}_{part}.csv"
        if unit.answered:
            unit.acquisition.record_to(path, meta)
        else:  # opened once it answered: its handshake's metadata (model...) in the file
            unit.pending = (path, meta)
        unit.recording_path, unit.recording = path, True
        unit.session.start()

    def stop_recording(self) -> None:
        self.folder = None
        for unit in self.units:
            if unit.recording and unit.acquisition and not unit.pending:
                unit.session.append(unit.acquisition.buffer.drain())
                unit.acquisition.stop_recording()
            unit.recording, unit.pending = False, None

    @property
    def recording_active(self) -> bool:
        return any(u.recording for u in self.units)

    # -- polling ------------------------------------------------------------------------------
    def poll(self) -> None:
        for index, unit in enumerate(self.units):
            acq = unit.acquisition
            if not acq:
                continue
            block = acq.buffer.drain()
            if unit.recording and not unit.pending:  # the session holds what the file does
                unit.session.append(block)
            while not acq.events.empty():
                self._handle(index, unit, acq.events.get_nowait())

    def _handle(self, index: int, unit: LiveUnit, event) -> None:
        log.info("unit %s: %s", unit.member.unit_id, event.message)
        if event.kind == "connected":
            unit.answered = True
            if unit.pending and unit.recording:
                unit.acquisition.record_to(*unit.pending)
            unit.pending = None
            return
        if event.kind == "disconnected":
            unit.recording = False  # the writer closed the file with everything in it
            unit.state, unit.message = "disconnected", event.message
        elif event.kind in ("error", "failed"):  # failed: no answer to the handshake
            unit.state, unit.message = "error", event.message
        else:
            return
        self.changed.emit(index)
