"""The set window: several units calibrated in one session (File > Calibrate a set of units...,
or ``magcal-studio --units N``).

Units and segments (a table and a body map) -> connect all -> one status card per unit and
guidance through the segments -> compute all on the worker pool -> a summary of all units with
a drill-down to each unit's results page -> export of the set (profiles and ``set.json``) to
the library or a folder, and a set report. The logic (walk order, which units still need
motion, export) is in :mod:`magcal.unit_set`; this window shows it.

Timers: the controller polls the ports every 30 ms, the cards redraw every ``DISPLAY_MS``,
guidance for each recording unit runs on the worker pool every ``GUIDANCE_MS`` and method 1
(for the coverage) every ``LIVE_FIT_MS`` (less often beyond ``UNITS_AT_FULL_PACE`` units);
nothing blocks the GUI thread.
"""

from __future__ import annotations

import logging
import math
import time
from pathlib import Path

from PySide6.QtCore import QTimer, Signal
from PySide6.QtWidgets import (
    QFileDialog,
    QHBoxLayout,
    QMainWindow,
    QStackedWidget,
    QVBoxLayout,
    QWidget,
)

from magcal import library
from magcal.errors import InputError
from magcal.guidance import Guidance
from magcal.unit_set import (
    SetMember,
    UnitOutcome,
    default_members,
    duplicate_segments,
    export_set,
    library_set_folder,
    needs_motion,
    next_instruction,
    readiness_summary,
)

from .. import tasks
from ..pages.base import Context
from ..pages.results import ResultsPage
from ..pages.session import SessionDetails
from ..widgets.message_bar import MessageBar
from ..widgets.segment_picture import segment_text
from ..widgets.step_list import StepList
from ..workers import JobRunner
from . import jobs
from .cards import TRACE_SECONDS
from .controller import UnitSetController
from .pages import ComputePage, DrillDown, LivePage, ResultsStack, SetupPage, SummaryPage

log = logging.getLogger("magcal_studio")
DISPLAY_MS = 30
STATS_EVERY = 8  # display ticks between two updates of the rate and loss badges
GUIDANCE_MS = 500
LIVE_FIT_MS = 2000
#: Beyond this many units, each unit's live analysis runs less often (two cores share them all).
UNITS_AT_FULL_PACE = 4
STEPS = ("Units and segments", "Connect and move", "Compute all", "Results")


class UnitSetWindow(QMainWindow):
    closed = Signal()

    def __init__(self, units: int = 3, *, members: list[SetMember] | None = None,
                 time_scale: float = 1.0, simulated_rate_hz: float | None = None,
                 unit_options: dict[int, dict] | None = None, jobs_runner: JobRunner | None = None,
                 recordings_root: Path | None = None, protocol: str = "", parent=None):
        """``unit_options`` (per unit index) go to a simulated unit's emulator (tests: seed,
        unplug_after); ``recordings_root`` defaults to the library's recordings folder;
        ``protocol`` is every listed unit's at first (each row can change it)."""
        super().__init__(parent)
        self.setWindowTitle("magcal studio: calibrate a set of units")
        self.unit_options = {i: dict(o) for i, o in (unit_options or {}).items()}
        self.recordings_root = recordings_root
        self.messages = MessageBar()
        self.jobs = jobs_runner or JobRunner(self)
        self.controller = UnitSetController(self, time_scale=time_scale,
                                            simulated_rate_hz=simulated_rate_hz)
        self.controller.changed.connect(self._unit_changed)
        self.guidance: dict[int, Guidance | None] = {}
        self._reconnecting: set[int] = set()  # units whose Reconnect awaits its port
        self.fits: dict[int, object] = {}
        self._live_jobs: dict[tuple[str, int], object] = {}
        self.compute_jobs: dict[int, object] = {}
        self.outcomes: list[UnitOutcome] = []
        self.unit_results_by_index: dict[int, tasks.SessionResult] = {}
        self.exported: dict | None = None
        self.set_folder: Path | None = None
        self.recording_folder: Path | None = None
        self.athlete_id = ""
        self._build()
        self.setup.set_members(members or default_members(units))
        if protocol:
            self.setup.set_protocol(protocol)
        self._ticks = 0
        self._display_timer = QTimer(self, interval=DISPLAY_MS, timeout=self.refresh_cards)
        self._guidance_timer = QTimer(self, interval=GUIDANCE_MS, timeout=self._request_guidance)
        self._fit_timer = QTimer(self, interval=LIVE_FIT_MS, timeout=self._request_fits)
        self.go(0)
        self.resize(1280, 800)

    # -- layout -------------------------------------------------------------------------------
    def _build(self) -> None:
        self.setup = SetupPage()
        self.setup.connect_requested.connect(self.connect_all)
        self.live = LivePage()
        self.live.start_button.clicked.connect(self.start_motion)
        self.live.stop_button.clicked.connect(self.stop_and_compute)
        self.live.back_button.clicked.connect(self.back_to_setup)
        self.live.reconnect_requested.connect(self.reconnect_unit)
        self.compute = ComputePage()
        self.compute.cancel_button.clicked.connect(self.cancel_compute)
        results = ResultsPage(Context(None, self.jobs, self.messages, SessionDetails()))
        results.heading.hide()
        results.record_validation.hide()  # a second motion is a single-unit flow
        results.validate_requested.connect(self._validate_dialog)
        self.unit_results = results
        self.summary = SummaryPage()
        self.summary.drill_down.connect(self.show_unit)
        self.summary.library_button.clicked.connect(lambda: self.export(to_library=True))
        self.summary.folder_button.clicked.connect(self._export_dialog)
        self.summary.report_button.clicked.connect(self._report_dialog)
        self.summary.new_button.clicked.connect(self.back_to_setup)
        self.drill = DrillDown(results)
        self.results = ResultsStack(self.summary, self.drill)
        self.stack = QStackedWidget()
        for page in (self.setup, self.live, self.compute, self.results):
            self.stack.addWidget(page)
        self.steps = StepList([f"{i}. {s}" for i, s in enumerate(STEPS, 1)])
        self.steps.itemClicked.connect(lambda _item: self.steps.setCurrentRow(
            self.stack.currentIndex()))  # the buttons move on; the list only shows where
        right = QVBoxLayout()
        right.addWidget(self.messages)
        right.addWidget(self.stack, 1)
        central = QWidget()
        layout = QHBoxLayout(central)
        layout.addWidget(self.steps)
        layout.addLayout(right, 1)
        self.setCentralWidget(central)

    def go(self, index: int) -> None:
        self.stack.setCurrentIndex(index)
        self.steps.setCurrentRow(index)

    @property
    def units(self):
        return self.controller.units

    # -- step 1 -> 2: connect -----------------------------------------------------------------
    def connect_all(self) -> None:
        members = self.setup.members()
        if not members:
            self.messages.show_message("no unit listed: add one per sensor strapped on", "warn")
            return
        twice = duplicate_segments(members)
        if twice:
            self.messages.show_message(f"{', '.join(twice)}: more than one unit on it; give "
                                       "each unit its own segment", "warn")
            return
        self.athlete_id = self.setup.athlete.text().strip()
        self.controller.set_members(members, self.unit_options, self.setup.protocols())
        self.guidance, self.fits = {}, {}
        columns = 4 if len(members) > 6 else 3 if len(members) > 2 else max(1, len(members))
        self.live.set_cards([f"{m.unit_id}: {_segment(m)}" for m in members], columns)
        self.messages.hide()
        self.controller.connect_all()  # each port opens on a worker: _unit_changed follows
        self.live.start_button.setEnabled(True)
        self.live.stop_button.setEnabled(False)
        self.live.instruction.setText("Every unit streams: check each card's rate, then press "
                                      "'Start the motion'.")
        self._display_timer.start()
        self.go(1)
        self._refresh_guidance_view()

    def back_to_setup(self) -> None:
        self._stop_live()
        self.controller.disconnect_all()
        self._display_timer.stop()
        self.go(0)

    def _unit_changed(self, index: int) -> None:
        unit = self.units[index]
        if unit.state == "disconnected":
            samples = unit.session.samples
            kept = (f"; its {samples} samples recorded so far are kept in "
                    f"{unit.recording_path}" if unit.recording_path else "")
            self.messages.show_message(f"{unit.member.unit_id} ({_segment(unit.member)}): "
                                       f"{unit.message}{kept}. The other units go on.", "error")
        elif unit.state == "error":
            failed = [f"{u.member.unit_id}: {u.message}" for u in self.units
                      if u.state == "error"]
            others = "" if len(failed) == len(self.units) else ". The other units go on."
            self.messages.show_message("; ".join(failed) + others, "error")
        elif unit.state == "connected" and index in self._reconnecting:
            self._reconnecting.discard(index)
            again = (f"; it records again into {unit.recording_path.name}, the earlier file is "
                     "kept" if unit.recording else "")
            self.messages.show_message(f"{unit.member.unit_id} connected again{again}.", "info")
        self._refresh_guidance_view()

    def reconnect_unit(self, index: int) -> None:
        """A card's Reconnect: that unit alone connects again (and records again, into a new
        file, while the set records); the others go on."""
        self.guidance.pop(index, None)
        self.fits.pop(index, None)
        self.live.cards[index].reset()
        self._reconnecting.add(index)  # _unit_changed says so once its port is open
        self.controller.reconnect(index)

    # -- step 2: the motion -------------------------------------------------------------------
    def start_motion(self) -> None:
        """Record every connected unit from now on (simulated units start their motion)."""
        stamp = time.strftime("%Y%m%dT%H%M%S")
        root = self.recordings_root or library.recordings_dir()
        self.recording_folder = root / f"set_{stamp}_{self.athlete_id or 'athlete'}"
        self.controller.start_recording(self.recording_folder, self.athlete_id)
        self.guidance, self.fits = {}, {}
        for card in self.live.cards:
            card.reset()
        self.live.start_button.setEnabled(False)
        self.live.stop_button.setEnabled(True)
        slower = max(1, math.ceil(len(self.units) / UNITS_AT_FULL_PACE))
        self._guidance_timer.start(GUIDANCE_MS * slower)
        self._fit_timer.start(LIVE_FIT_MS * slower)
        self._refresh_guidance_view()

    def _stop_live(self) -> None:
        for timer in (self._guidance_timer, self._fit_timer):
            timer.stop()
        for job in self._live_jobs.values():
            job.cancel()

    def _request_guidance(self) -> None:
        for index, unit in enumerate(self.units):
            key = ("guidance", index)
            if key in self._live_jobs or not unit.session.samples:
                continue
            if not unit.recording and self.guidance.get(index) is not None:
                continue  # gone: its last guidance stays
            self._live(key, jobs.live_guidance, unit.session.snapshot(), unit.member.segment,
                       self.fits.get(index),
                       on_finished=lambda g, i=index: self._guided(i, g))

    def _request_fits(self) -> None:
        for index, unit in enumerate(self.units):
            key, advice = ("fit", index), self.guidance.get(index)
            if key in self._live_jobs or not unit.recording or not (advice and
                                                                    advice.can_calibrate):
                continue
            self._live(key, jobs.live_method1, unit.session.snapshot(),
                       on_finished=lambda c, i=index: c is not None and self.fits.update({i: c}))

    def _live(self, key, fn, *args, on_finished) -> None:
        self._live_jobs[key] = self.jobs.start(
            fn, *args, on={"finished": on_finished,
                           "failed": lambda m: log.warning("live analysis: %s", m),
                           "done": lambda: self._live_jobs.pop(key, None)})

    def _guided(self, index: int, guidance: Guidance) -> None:
        if not self._guidance_timer.isActive():
            return  # arrived after the motion ended
        self.guidance[index] = guidance
        self._refresh_guidance_view(only=index)

    def _refresh_guidance_view(self, only: int | None = None) -> None:
        """The instruction, the summary, the body map, and the cards (only one: its
        guidance arrived; the others' state has not changed)."""
        members = [u.member for u in self.units]
        gone = self.controller.gone
        recording = self.controller.recording_active
        if recording:
            self.live.instruction.setText(next_instruction(members, self.guidance, gone))
        waiting = needs_motion(members, self.guidance, gone)
        self.live.summary.set(readiness_summary(members, self.guidance, gone),
                              "pass" if recording and not waiting else "warn" if recording
                              else "idle")
        self.live.waiting.setText(
            "Still need motion: " + ", ".join(members[i].unit_id for i in waiting)
            if recording and waiting else "")
        marks = {}
        for index, unit in enumerate(self.units):
            state = ("fail" if index in gone else "pass" if index not in waiting else
                     "warn" if recording else "idle")
            marks[(unit.member.segment, unit.member.side)] = (unit.member.unit_id, state)
            card = self.live.cards[index] if index < len(self.live.cards) else None
            if card and only in (None, index):
                card.show_guidance(self.guidance.get(index), index in self.fits)
                card.show_state(*self._card_state(index, unit, gone, waiting, recording),
                                can_reconnect=index in gone)
        current = members[waiting[0]] if recording and waiting else None
        self.live.body_map.set_marks(marks, (current.segment, current.side) if current else None)

    def _card_state(self, index, unit, gone, waiting, recording) -> tuple[str, str]:
        if unit.state == "connecting":
            return "connecting", "idle"
        if unit.state == "error":
            return "not connected", "fail"
        if index in gone:
            return ("disconnected, kept on disk" if unit.session.samples else "disconnected",
                    "fail")
        if not recording:
            return "connected, not recording", "idle"
        advice = self.guidance.get(index)
        if index not in waiting:
            return "ready", "pass"
        if advice and advice.can_calibrate:
            return "calibratable, keep moving", "warn"
        return "keep moving", "warn"

    def refresh_cards(self) -> None:
        """The display timer: the traces every tick, rates and losses every
        ``STATS_EVERY`` ticks (their numbers change slowly); never per sample."""
        self._ticks += 1
        for unit, card in zip(self.units, self.live.cards, strict=True):
            if self._ticks % STATS_EVERY == 1:
                stats = unit.stats()
                card.show_stream(stats.rate_hz, unit.losses, unit.session.samples / max(
                    1.0, unit.acquisition.rate_hz if unit.acquisition else 1.0),
                    unit.connected)
                card.show_identity(unit.member.unit_id, _segment(unit.member),
                                   unit.said_id)
            latest = unit.latest(TRACE_SECONDS / self.controller.time_scale
                                 if unit.simulated else TRACE_SECONDS)
            if latest is not None and len(latest):
                card.trace.set_values((latest.gyr ** 2).sum(axis=1) ** 0.5)

    # -- step 3: compute ----------------------------------------------------------------------
    def stop_and_compute(self) -> None:
        self._stop_live()
        self.controller.stop_recording()
        self.controller.disconnect_all()
        self._display_timer.stop()
        self.compute_all()

    def compute_all(self, recordings: list[Path | None] | None = None) -> None:
        """Every unit's recording computed on the worker pool (one job each)."""
        if recordings is None:
            recordings = [u.recording_path for u in self.units]
        members = [u.member for u in self.units]
        self.outcomes = [UnitOutcome(m, p) for m, p in zip(members, recordings, strict=True)]
        self.unit_results_by_index = {}
        self.compute.set_units([f"{m.unit_id} ({_segment(m)})" for m in members])
        self.compute.status.setText(f"Computing every method for {len(members)} units on "
                                    f"{self.jobs.pool.maxThreadCount()} workers. The athlete "
                                    "may relax.")
        self.go(2)
        for index, path in enumerate(recordings):
            if path is None or not Path(path).exists():
                self._computed_failed(index, "nothing was recorded from this unit: check its "
                                      "cable and power, then record the set again")
                continue
            member = members[index]
            overrides = {"unit_id": member.unit_id, "segment": member.body,
                         **({"athlete_id": self.athlete_id} if self.athlete_id else {})}
            self.compute_jobs[index] = self.jobs.start(
                jobs.compute_unit, path, overrides,
                on={"progress": lambda p, text, i=index: self._compute_progress(i, p, text),
                    "finished": lambda r, i=index: self._computed(i, r),
                    "failed": lambda m, i=index: self._computed_failed(i, m),
                    "cancelled": lambda i=index: self._computed_failed(i, "cancelled"),
                    "done": lambda i=index: self._compute_done(i)})

    def _compute_progress(self, index: int, percent: int, text: str) -> None:
        self.compute.bars[index].setValue(percent)
        self.compute.texts[index].setText(text)

    def _computed(self, index: int, result: tasks.SessionResult) -> None:
        self.outcomes[index].session = result.session
        self.unit_results_by_index[index] = result
        self.compute.bars[index].setValue(100)
        self.compute.texts[index].setText(self.outcomes[index].cause or
                                          f"done: verdict {self.outcomes[index].verdict}")

    def _computed_failed(self, index: int, message: str) -> None:
        self.outcomes[index].refusal = message
        self.compute.texts[index].setText(f"refused: {message}")

    def _compute_done(self, index: int) -> None:
        self.compute_jobs.pop(index, None)
        if not self.compute_jobs:
            self.show_summary()

    def cancel_compute(self) -> None:
        for job in list(self.compute_jobs.values()):
            job.cancel()

    @property
    def computing(self) -> bool:
        return bool(self.compute_jobs)

    # -- step 4: results ----------------------------------------------------------------------
    def show_summary(self) -> None:
        self.summary.show_outcomes(self.outcomes)
        self.summary.saved.clear()
        self.exported = None
        self.results.setCurrentWidget(self.summary)
        self.go(3)

    def show_unit(self, index: int) -> None:
        outcome = self.outcomes[index]
        result = self.unit_results_by_index.get(index)
        if result is None:
            self.messages.show_message(f"{outcome.member.unit_id}: {outcome.cause}", "warn")
            return
        member, details = outcome.member, self.unit_results.context.session
        details.athlete_id, details.unit_id = self.athlete_id, member.unit_id  # its report's
        details.segment, details.side = member.segment, member.side or "left"
        self.drill.title.setText(f"{member.unit_id}: {_segment(member)}")
        self.unit_results.show_result(result)
        self.results.setCurrentWidget(self.drill)

    def export(self, folder: Path | None = None, to_library: bool = False) -> dict | None:
        """Profiles (the recommended method of each unit) and ``set.json``: to the library
        (``<data dir>/sets/...``, profiles in the per-unit library) or to ``folder``."""
        if not self.outcomes:
            return None
        if to_library:
            stamp = time.strftime("%Y%m%dT%H%M%S")
            folder = library_set_folder(self.athlete_id, stamp)
        try:
            doc = export_set(self.outcomes, folder, self.athlete_id, to_library=to_library)
        except (InputError, OSError) as exc:
            self.messages.show_message(f"the set could not be exported ({exc}): choose another "
                                       "folder", "error")
            return None
        self.exported, self.set_folder = doc, Path(folder)
        written = sum(1 for e in doc["profiles"] if e["profile"])
        self.summary.saved.setText(f"{written} profile(s) and set.json saved in {folder}")
        log.info("set exported to %s", folder)
        return doc

    def _export_dialog(self) -> None:
        folder = QFileDialog.getExistingDirectory(self, "Export the set to")
        if folder:
            self.export(Path(folder))

    def _report_dialog(self) -> None:
        path, _ = QFileDialog.getSaveFileName(self, "Write the set report", "set-report.pdf",
                                              "PDF (*.pdf)")
        if path:
            self.write_report(Path(path))

    def write_report(self, path: Path) -> Path | None:
        from .report import write_set_report
        try:
            return write_set_report(path, self.outcomes, self.unit_results_by_index,
                                    self.exported, self.set_folder, self.athlete_id)
        except OSError as exc:
            self.messages.show_message(f"the report could not be written ({exc}): choose "
                                       "another file", "error")
            return None

    def _validate_dialog(self) -> None:
        result = self.unit_results.result
        path, _ = QFileDialog.getOpenFileName(self, "Open a validation recording", "",
                                              "Recordings (*.csv *.csv.gz);;All files (*)")
        if path and result is not None:
            self.jobs.start(tasks.validate_recording, path, result.session,
                            on={"finished": self.unit_results.show_report,
                                "failed": lambda m: self.messages.show_message(m, "error")})

    # -- closing ------------------------------------------------------------------------------
    def closeEvent(self, event) -> None:
        self._stop_live()
        self.cancel_compute()
        self.controller.disconnect_all()
        self._display_timer.stop()
        self.unit_results.leaving()
        self.jobs.wait()
        self.controller.wait_stopped()
        self.closed.emit()
        super().closeEvent(event)


def _segment(member: SetMember) -> str:
    """"femur_l (left thigh)": the name written into the files and the operator's words."""
    return segment_text(member.segment, member.side)
