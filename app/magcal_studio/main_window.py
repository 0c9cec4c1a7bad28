"""The main window: the guided steps, menus, log, profile library and status badges."""

from __future__ import annotations

import logging
from pathlib import Path

from PySide6.QtCore import QEvent, Qt
from PySide6.QtGui import QAction, QKeySequence
from PySide6.QtWidgets import (
    QDockWidget,
    QFileDialog,
    QHBoxLayout,
    QMainWindow,
    QMessageBox,
    QPushButton,
    QVBoxLayout,
    QWidget,
)

import magcal
from magcal.errors import InputError
from magcal.profile import read_profile

from . import settings, tasks
from .import_dialog import show_import_dialog
from .pages.base import Context
from .pages.compute import ComputePage
from .pages.connect import ConnectPage
from .pages.motion import MotionPage
from .pages.results import ResultsPage
from .pages.session import SessionDetails, SessionPage
from .pages.still import StillPage
from .unit import SIMULATED, UnitController
from .widgets.badge import Badge
from .widgets.library_view import LibraryView, describe
from .widgets.log_view import LogView, QtLogHandler
from .widgets.message_bar import MessageBar
from .widgets.step_list import PageStack, StepList
from .workers import JobRunner

log = logging.getLogger("magcal_studio")
LAYOUT_SLACK_PX = 40  # the central layout's margins and spacing, the dock's separator
RECORDING_FILTER = "Recordings (*.csv *.csv.gz);;All files (*)"


class MainWindow(QMainWindow):
    def __init__(self, *, time_scale: float = 1.0, simulated_rate_hz: float | None = None,
                 unit_options: dict | None = None, simulated: bool = False,
                 autoconnect: bool = True):
        """``simulated`` forces the simulated unit; ``autoconnect`` connects at once when the
        simulated unit is the choice (nothing plugged in), so the app opens on live data."""
        super().__init__()
        self.setWindowTitle("magcal studio")
        self.log_handler = QtLogHandler()
        logging.getLogger("magcal_studio").addHandler(self.log_handler)
        logging.getLogger("magcal_studio").setLevel(logging.INFO)
        self.messages = MessageBar()
        unit = UnitController(self, time_scale=time_scale, simulated_rate_hz=simulated_rate_hz,
                              unit_options=unit_options)
        self.context = Context(unit,
                               JobRunner(self), self.messages, SessionDetails())
        self.connect_page = ConnectPage(self.context)
        self.session_page = SessionPage(self.context)
        self.still_page = StillPage(self.context)
        self.motion_page = MotionPage(self.context)
        self.compute_page = ComputePage(self.context)
        self.results_page = ResultsPage(self.context)
        self.validating = False  # the motion being recorded is a validation motion
        self.pages = [self.connect_page, self.session_page, self.still_page, self.motion_page,
                      self.compute_page, self.results_page]
        self._build_central()
        self._build_docks()
        self._build_menus()
        self._build_status()
        self._wire()
        self.go(0)
        self._restore_layout()
        self.warm_up()
        if simulated:
            self.connect_page.select_simulated()
        if autoconnect and self.connect_page.selected_port() == SIMULATED:
            self.connect_page.toggle_connection()

    # -- layout -------------------------------------------------------------------------------
    def _build_central(self) -> None:
        self.steps = StepList([f"{i}. {page.title}" for i, page in enumerate(self.pages, 1)])
        self.steps.itemClicked.connect(lambda item: self.go_to_step(self.steps.row(item)))
        self.stack = PageStack()
        for page in self.pages:
            self.stack.addWidget(page)
        self.back_button = QPushButton("< &Back")
        self.back_button.clicked.connect(lambda: self.go(self.stack.currentIndex() - 1))
        self.next_button = QPushButton("&Next >", default=True)
        self.next_button.clicked.connect(self.next_step)
        nav = QHBoxLayout()
        nav.addStretch(1)
        nav.addWidget(self.back_button)
        nav.addWidget(self.next_button)
        right = QVBoxLayout()
        right.addWidget(self.messages)
        right.addWidget(self.stack, 1)
        right.addLayout(nav)
        central = QWidget()
        layout = QHBoxLayout(central)
        layout.addWidget(self.steps)
        layout.addLayout(right, 1)
        self.setCentralWidget(central)

    def _build_docks(self) -> None:
        self.log_view = LogView(self.log_handler)
        self.log_dock = QDockWidget("Log", self, objectName="log")
        self.log_dock.setWidget(self.log_view)
        self.addDockWidget(Qt.DockWidgetArea.BottomDockWidgetArea, self.log_dock)
        self.log_dock.hide()
        self.library = LibraryView(self.messages)
        self.library_dock = QDockWidget("Profile library", self, objectName="library")
        self.library_dock.setWidget(self.library)
        self.addDockWidget(Qt.DockWidgetArea.RightDockWidgetArea, self.library_dock)
        self.library_dock.hide()
        self.library.width_wanted.connect(lambda _width: self._fit_library())

    def event(self, event) -> bool:
        if event.type() == QEvent.Type.LayoutRequest:  # before the window's minimum is set
            self._fit_steps()
        return super().event(event)

    def _library_width(self) -> int:
        """What the library dock needs: its minimum, or what shows its comparison whole."""
        frame = self.library_dock.width() - self.library.width()
        return max(self.library_dock.minimumSizeHint().width(),
                   self.library.wanted_width + frame)

    def _fit_steps(self) -> None:
        """The step list shows numbers only where the library dock beside the page would
        otherwise widen the window (at 1024 px it did, by 110 px)."""
        dock = self.library_dock
        needed = (self.steps.full_width() + self.stack.minimumSizeHint().width()
                  + self._library_width() + LAYOUT_SLACK_PX)
        if self.steps.set_compact(dock.isVisible() and not dock.isFloating()
                                  and needed > self.width()):
            self.centralWidget().layout().activate()  # before the dock is given its width

    def _fit_library(self) -> None:
        """The library dock as wide as its comparison needs, taken from the pages (the step
        list goes compact first where that is needed), never by widening the window."""
        self._fit_steps()
        self.resizeDocks([self.library_dock], [self._library_width()],
                         Qt.Orientation.Horizontal)

    def _action(self, menu, text: str, slot, shortcut=None) -> QAction:
        action = menu.addAction(text)
        action.triggered.connect(slot)
        if shortcut is not None:
            action.setShortcut(QKeySequence(shortcut))
        return action

    def _build_menus(self) -> None:
        bar = self.menuBar()
        file = bar.addMenu("&File")
        self._action(file, "&Open recording...", self._open_recording_dialog,
                     QKeySequence.StandardKey.Open)
        self._action(file, "&Import...", lambda: show_import_dialog(self), "Ctrl+I")
        self._action(file, "Calibrate a s&et of units...", lambda: self.open_unit_set(),
                     "Ctrl+Shift+E")
        self._action(file, "Save recording &as...", self._save_recording_dialog,
                     QKeySequence.StandardKey.SaveAs)
        self._action(file, "Open &profile...", self._open_profile_dialog, "Ctrl+P")
        self._action(file, "&Save profile to library", self.results_page.save_profiles,
                     QKeySequence.StandardKey.Save)
        file.addSeparator()
        self._action(file, "&Quit", self.close, QKeySequence.StandardKey.Quit)
        session = bar.addMenu("&Session")
        self._action(session, "&New session", lambda: self.go(1), QKeySequence.StandardKey.New)
        self._action(session, "&Validate on a second recording...", self._validate_dialog)
        view = bar.addMenu("&View")
        for dock, shortcut in ((self.log_dock, "Ctrl+Shift+L"), (self.library_dock, "Ctrl+L")):
            action = dock.toggleViewAction()
            action.setShortcut(QKeySequence(shortcut))
            view.addAction(action)
        help_menu = bar.addMenu("&Help")
        self._action(help_menu, "&About magcal studio", self.about)

    def _build_status(self) -> None:
        self.engine = Badge("calibration engine: preparing", "warn")
        self.statusBar().addPermanentWidget(self.engine)

    def _wire(self) -> None:
        for page in self.pages:
            page.advance.connect(lambda: self.go(self.stack.currentIndex() + 1))
            page.go_to.connect(lambda title: self.go([p.title for p in self.pages].index(title)))
        self.motion_page.stopped.connect(self._motion_stopped)
        self.compute_page.computed.connect(self._computed)
        self.results_page.validate_requested.connect(self._validate_dialog)
        self.results_page.record_validation_requested.connect(self.record_validation)

    # -- navigation ---------------------------------------------------------------------------
    def go(self, index: int) -> None:
        index = max(0, min(index, len(self.pages) - 1))
        current = self.stack.currentWidget()
        if current is not None and current is not self.pages[index]:
            current.leaving()
        self.stack.setCurrentIndex(index)
        self.steps.setCurrentRow(index)
        self.pages[index].entered()
        self.back_button.setEnabled(index in (1, 2, 3))
        self.next_button.setEnabled(index in (0, 1))

    def go_to_step(self, index: int) -> None:
        """Clicking a step: going back is always allowed, forward only to results."""
        if index <= 1 or (index == 5 and self.results_page.result is not None):
            self.go(index)
        else:
            self.steps.setCurrentRow(self.stack.currentIndex())

    def next_step(self) -> None:
        missing = self.stack.currentWidget().ready_to_leave()
        if missing:
            self.messages.show_message(missing, "warn")
            return
        self.messages.hide()
        self.go(self.stack.currentIndex() + 1)

    def record_validation(self) -> None:
        """A second motion, scored with this session's calibrations (Table 2) when it ends."""
        if not self.context.unit.is_connected:
            self.messages.show_message("no sensor unit connected: connect one on the Connect "
                                       "page, then record the validation motion", "warn")
            return
        self.validating = self.motion_page.validation = True
        self.go(self.pages.index(self.still_page))

    def _motion_stopped(self) -> None:
        if self.validating:
            self.validating = self.motion_page.validation = False
            self.validate_with(self.context.unit.last_recording)
            self.go(self.pages.index(self.results_page))
            return
        self.compute_page.set_recording(self.context.unit.last_recording)
        self.go(self.pages.index(self.compute_page))

    def _computed(self, result: tasks.SessionResult) -> None:
        self.results_page.show_result(result)
        self.go(self.pages.index(self.results_page))

    # -- files --------------------------------------------------------------------------------
    def open_recording(self, path: str | Path) -> None:
        """Redo a session offline from a recording file."""
        log.info("opening recording %s", path)
        self.compute_page.set_recording(Path(path))
        self.go(self.pages.index(self.compute_page))

    def _open_recording_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Open a recording", "", RECORDING_FILTER)
        if path:
            self.open_recording(path)

    def _save_recording_dialog(self) -> None:
        result = self.results_page.result
        if result is None:
            self.messages.show_message("no recording to save yet: record or open one first",
                                       "warn")
            return
        path, _ = QFileDialog.getSaveFileName(self, "Save the recording", "", RECORDING_FILTER)
        if path:
            self.context.jobs.start(
                tasks.save_recording, result.recording, path,
                on={"finished": lambda p: log.info("recording saved to %s", p),
                    "failed": lambda m: self.messages.show_message(m, "error")})

    def open_profile(self, path: str | Path) -> dict | None:
        """Show a profile file; a broken one gives a message naming the problem."""
        try:
            doc = read_profile(path)
        except InputError as exc:
            self.messages.show_message(str(exc), "error")
            return None
        self.library.show_text(f"{path}\n{describe(doc)}")
        self.library_dock.show()
        return doc

    def _open_profile_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Open a profile", str(settings.profiles_dir()),
                                              "Profiles (*.json);;All files (*)")
        if path:
            self.open_profile(path)

    def validate_with(self, path: str | Path):
        result = self.results_page.result
        if result is None:
            self.messages.show_message("compute a calibration first, then validate it on a "
                                       "second recording", "warn")
            return None
        return self.context.jobs.start(
            tasks.validate_recording, path, result.session,
            on={"finished": self._validated,
                "failed": lambda m: self.messages.show_message(m, "error")})

    def _validated(self, report) -> None:
        self.results_page.show_report(report)
        self.results_page.tabs.setCurrentWidget(self.results_page.table2)

    def _validate_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Open a validation recording", "",
                                              RECORDING_FILTER)
        if path:
            self.validate_with(path)

    def open_unit_set(self, units: int = 3):
        """Several units in one session: the set window (its own units and worker jobs)."""
        from .unit_set.window import UnitSetWindow
        self.unit_set = UnitSetWindow(units, time_scale=self.context.unit.time_scale)
        self.unit_set.show()
        return self.unit_set

    # -- application --------------------------------------------------------------------------
    def warm_up(self) -> None:
        self.context.jobs.start(tasks.warm_up, on={
            "finished": lambda _: self.engine.set("calibration engine: ready", "ok"),
            "failed": lambda m: self.engine.set("calibration engine: failed", "fail")})

    def about(self) -> None:
        QMessageBox.about(self, "About magcal studio",
                          f"<b>magcal studio</b> {magcal.__version__}<br>In-situ magnetometer "
                          "calibration for body-worn IMUs (gyro-aided EKF after Kondo et al.)."
                          "<br>Open source, MIT licence.")

    def _restore_layout(self) -> None:
        store = settings.settings()
        geometry, state = store.value("window/geometry"), store.value("window/state")
        if geometry is not None:
            self.restoreGeometry(geometry)
        else:
            self.resize(1280, 820)
        if state is not None:
            self.restoreState(state)

    def closeEvent(self, event) -> None:
        store = settings.settings()
        store.setValue("window/geometry", self.saveGeometry())
        store.setValue("window/state", self.saveState())
        self.stack.currentWidget().leaving()
        self.context.unit.disconnect_unit()
        self.context.jobs.wait()
        logging.getLogger("magcal_studio").removeHandler(self.log_handler)
        super().closeEvent(event)
