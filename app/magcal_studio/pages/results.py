"""Step 6: results (Table 1, quality, convergence, posture, Table 2, 3D replay) and export."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
from PySide6.QtCore import Qt, QTimer, Signal
from PySide6.QtWidgets import (
    QCheckBox,
    QComboBox,
    QFileDialog,
    QHBoxLayout,
    QHeaderView,
    QLabel,
    QMessageBox,
    QPushButton,
    QSlider,
    QTableWidget,
    QTableWidgetItem,
    QTabWidget,
    QTreeWidget,
    QTreeWidgetItem,
    QVBoxLayout,
    QWidget,
)

from magcal import library
from magcal.errors import InputError
from magcal.profile import write_profile
from magcal.session import refusal_of

from .. import tasks
from ..figures import PostureFigures, build, from_report
from ..widgets.orientation3d import Body, make_orientation_view
from ..widgets.plots import ConvergencePlot, PosturePlot
from ..widgets.tables import ValidationTables
from ..widgets.theme import SERIES_COLOURS, state_colour
from .base import Page

log = logging.getLogger("magcal_studio")
REPLAY_MS = 33
REPLAY_HZ = 30.0  # frames of the 3D replay per second of recording
TABLE1_TIP = ("G: sensitivity (raw units per unit field), B: offset (raw units), \u03c8 \u03b8 "
              "\u03c6: Z-Y-Z alignment angles (near \u03b8 = 0 only \u03c8 + \u03c6 is "
              "determined, hence their large sigmas), S: off-diagonal soft iron, gyro bias and "
              "magnetometer lag (refined method); \u00b1 1 sigma where the method estimates "
              "it; '-' where the method's model fixes the parameter")


def poor_profiles_text(session, methods: list[str]) -> str:
    """What ``magcal calibrate`` says when it refuses these profiles (the failed checks and
    their remedies), and that saving is its ``--accept-poor``: the file is marked fail."""
    said = "\n\n".join(f"{session.results[m].info.label} refused: "
                         f"{refusal_of(session.results[m])}" for m in methods)
    return (f"The command line refuses {'this profile' if len(methods) == 1 else 'these'}:"
            f"\n\n{said}\n\nSaving here is its --accept-poor: the profile is written marked "
            "'fail' (quality verdict fail in the file) and may give wrong headings. "
            "Save it anyway?")


class ResultsPage(Page):
    title = "Results"
    validate_requested = Signal()        # on a recording file
    record_validation_requested = Signal()  # on a second motion recorded now

    def __init__(self, context, parent=None):
        super().__init__(context, parent)
        self.result: tasks.SessionResult | None = None
        self.saved: list[Path] = []
        self.tabs = QTabWidget()
        self.table1 = QTableWidget(toolTip=TABLE1_TIP, alternatingRowColors=True)
        self.table1.setEditTriggers(QTableWidget.EditTrigger.NoEditTriggers)
        self.table1.horizontalHeader().setSectionResizeMode(QHeaderView.ResizeMode.Stretch)
        self.quality = QTreeWidget()
        self.quality.setHeaderLabels(["method / check", "verdict", "measured, and what to do"])
        self.convergence = ConvergencePlot()
        self.posture = PosturePlot()
        self.table2 = ValidationTables()
        self.figures: PostureFigures | None = None
        self._frames = np.zeros(0, dtype=int)  # the samples the 3D replay steps through
        self.tabs.addTab(self.table1, "Table 1")
        self.tabs.addTab(self.quality, "Quality")
        self.tabs.addTab(self.convergence, "Convergence")
        self.tabs.addTab(self.posture, "Posture (Figs. 3-5)")
        self.tabs.addTab(self.table2, "Table 2")
        self.tabs.addTab(self._replay_tab(), "3D replay")
        self.body.addWidget(self.tabs, 1)
        self.body.addLayout(self._export_bar())

    def _replay_tab(self) -> QWidget:
        tab = QWidget()
        self.orientation = make_orientation_view()
        self.play = QPushButton("Play", checkable=True)
        self.play.toggled.connect(self._toggle_replay)
        self.frame = QSlider(Qt.Orientation.Horizontal)
        self.frame.valueChanged.connect(self._show_frame)
        self.frame_label = QLabel()
        self.frame_label.setMinimumWidth(self.frame_label.fontMetrics().horizontalAdvance(
            "0000.0 s"))
        self.posture.cursor_moved.connect(self._cursor_moved)
        self.posture.series_toggled.connect(lambda: self._show_frame(self.frame.value()))
        controls = QHBoxLayout()
        for widget in (self.play, self.frame, self.frame_label):
            controls.addWidget(widget)
        self.shaded = QComboBox(toolTip="The series drawn as the shaded segment; the other "
                                "series ticked in the posture tab are outlines (with a "
                                "reference only: without one their headings differ)")
        self.shaded.setSizeAdjustPolicy(QComboBox.SizeAdjustPolicy.AdjustToContents)
        self.shaded.currentTextChanged.connect(lambda _: self._show_frame(self.frame.value()))
        controls.addWidget(QLabel("shaded:"))
        controls.addWidget(self.shaded)
        layout = QVBoxLayout(tab)
        layout.addWidget(self.orientation, 1)
        layout.addLayout(controls)
        self._replay = QTimer(self, interval=REPLAY_MS, timeout=self._next_frame)
        return tab

    def _export_bar(self) -> QVBoxLayout:
        """Two rows: export (what, where, what happened), then validation and the report
        (below the tabs, not beside them: the tabs keep the page's width at 1024 px)."""
        self.method = QComboBox(toolTip="The method whose profile is saved (the recommended "
                                "one is preselected)")
        # Filled after the first show: grow with the method names, not stay empty-sized.
        self.method.setSizeAdjustPolicy(QComboBox.SizeAdjustPolicy.AdjustToContents)
        self.all_methods = QCheckBox("all methods")
        self.save_button = QPushButton("&Save to library")
        self.save_button.clicked.connect(lambda: self.save_profiles())
        save_as = QPushButton("Save &as...")
        save_as.clicked.connect(self._save_as_dialog)
        validate = QPushButton("&Validate on a second recording...")
        validate.clicked.connect(self.validate_requested)
        self.record_validation = QPushButton("Record a validation &motion")
        self.record_validation.clicked.connect(self.record_validation_requested)
        report = QPushButton("Save &report...", toolTip="One PDF with the session, Table 1, "
                             "the verdicts, Table 2, Figs. 3-5, a 3D snapshot and the saved "
                             "profiles with their sha256")
        report.clicked.connect(self._save_report_dialog)
        # short text, wrapped where the page is narrow; the full paths are its tooltip
        self.saved_label = QLabel(wordWrap=True)
        export, validation = QHBoxLayout(), QHBoxLayout()
        for widget in (QLabel("Export profile"), self.method, self.all_methods,
                       self.save_button, save_as):
            export.addWidget(widget)
        export.addWidget(self.saved_label, 1)
        validation.addWidget(validate)
        validation.addWidget(self.record_validation)
        validation.addStretch(1)
        validation.addWidget(report)
        rows = QVBoxLayout()
        rows.addLayout(export)
        rows.addLayout(validation)
        return rows

    # -- showing a result ---------------------------------------------------------------------
    def show_result(self, result: tasks.SessionResult) -> None:
        self.result, self.saved = result, []
        self.saved_label.clear()
        labels = {tasks.method_label(m): cal for m, cal in result.calibrations.items()}
        advice = result.session.recommendation()
        self.say(f"{len(result.calibrations)} calibrations of {result.recording.name} "
                 f"({len(result.recording)} samples, {result.recording.duration:.0f} s). "
                 f"Recommended: {advice.reason}.")
        self.method.clear()
        for method, outcome in result.session.results.items():
            if outcome.calibration is not None:
                self.method.addItem(f"{outcome.info.label} ({outcome.verdict})", method)
        self.method.setCurrentIndex(max(0, self.method.findData(advice.method)))
        self._fill_table1(result)
        self._fill_quality(result)
        self.convergence.show_histories(labels)
        self.figures = None
        self.orientation.set_segment(self.context.session.body)
        self.show_report(result.report)

    def show_report(self, report) -> None:
        """Table 2 and, when it has a reference, Figs. 3-5 and the 3D replay of ``report``
        (a validation trial replaces the calibration recording there)."""
        self.table2.show_report(report)
        if report is not None and report.rows:
            self.show_figures(from_report(report))
        elif self.figures is None and self.result is not None:
            self.show_figures(build(self.result.recording.name, self.result.posture_time,
                                    self.result.posture_euler))

    def show_figures(self, figures: PostureFigures) -> None:
        self.figures = figures
        self.posture.show_figures(figures)
        self.shaded.blockSignals(True)
        self.shaded.clear()
        self.shaded.addItems(list(figures.euler))
        self.shaded.setCurrentIndex(0 if figures.has_reference else self.shaded.count() - 1)
        self.shaded.blockSignals(False)
        time = figures.time
        rate = 1.0 / np.median(np.diff(time)) if len(time) > 1 else REPLAY_HZ
        self._frames = np.arange(0, len(time), max(1, int(round(rate / REPLAY_HZ))))
        self.frame.setRange(0, max(0, len(self._frames) - 1))
        self.frame.setValue(0)
        self._show_frame(0)

    def _fill_table1(self, result: tasks.SessionResult) -> None:
        """The session's Table 1 rows (the paper's order psi, theta, phi; then what richer
        models add), one column per calibration."""
        rows, methods = result.session.table1(), list(result.calibrations)
        self.table1.setColumnCount(len(methods))
        self.table1.setRowCount(len(rows))
        self.table1.setHorizontalHeaderLabels([tasks.method_label(m) for m in methods])
        self.table1.setVerticalHeaderLabels([f"{r.symbol} ({r.unit})" for r in rows])
        for row, parameter in enumerate(rows):
            texts = parameter.texts()
            for column, method in enumerate(methods):
                self._set(row, column, texts[method])

    def _set(self, row: int, column: int, text: str) -> None:
        item = QTableWidgetItem(text)
        item.setTextAlignment(Qt.AlignmentFlag.AlignRight | Qt.AlignmentFlag.AlignVCenter)
        self.table1.setItem(row, column, item)

    def _fill_quality(self, result: tasks.SessionResult) -> None:
        """Each method's verdict and checks (the one set of rules, as the command line)."""
        self.quality.clear()
        for method, outcome in result.session.results.items():
            top = QTreeWidgetItem([tasks.method_label(method), outcome.verdict,
                                   outcome.refusal])
            top.setForeground(1, state_colour("fail" if outcome.verdict == "refused"
                                              else outcome.verdict))
            for check in outcome.checks:
                measured = check["message"].removeprefix(check["name"]).lstrip(": ")
                item = QTreeWidgetItem([check["name"], check["verdict"], measured])
                item.setForeground(1, state_colour(check["verdict"]))
                top.addChild(item)
            self.quality.addTopLevelItem(top)
        self.quality.expandAll()
        for column in range(2):
            self.quality.resizeColumnToContents(column)

    # -- replay -------------------------------------------------------------------------------
    def _toggle_replay(self, playing: bool) -> None:
        if playing:
            self._replay.start()
        else:
            self._replay.stop()
        self.play.setText("Pause" if playing else "Play")

    def _next_frame(self) -> None:
        if self.frame.value() >= self.frame.maximum():
            self.play.setChecked(False)
            return
        self.frame.setValue(self.frame.value() + 1)

    def _show_frame(self, index: int) -> None:
        if self.figures is None or not len(self._frames):
            return
        sample = self._frames[min(index, len(self._frames) - 1)]
        seconds = float(self.figures.time[sample])
        self.orientation.set_bodies(self.replay_bodies(sample))
        self.orientation.set_caption(f"{self.figures.source}, t = {seconds:.1f} s")
        self.frame_label.setText(f"{seconds:.1f} s")
        self.posture.set_cursor(seconds)

    def replay_bodies(self, sample: int) -> list[Body]:
        """The chosen series shaded; with a reference, the other ticked series as outlines
        in their plot colours (they share its world frame)."""
        rotations = self.figures.rotations(sample)
        chosen = self.shaded.currentText()
        others = [name for name in self.posture.shown() if name in rotations
                  and name != chosen] if self.figures.has_reference else []
        shown = ([chosen] if chosen in rotations else []) + others
        estimators = self.figures.estimators
        colour = lambda name: ("" if name not in estimators else  # noqa: E731
                               SERIES_COLOURS[estimators.index(name) % len(SERIES_COLOURS)])
        return [Body(name, rotations[name], colour(name)) for name in shown]

    def _cursor_moved(self, seconds: float) -> None:
        if self.figures is None or not len(self._frames):
            return
        sample = self.figures.at(seconds)
        self.frame.setValue(int(np.searchsorted(self._frames, sample)))

    def save_report(self, path) -> Path | None:
        """The session report PDF (see :mod:`magcal_studio.report`) at ``path``."""
        from ..report import ReportInputs, write_report
        if self.result is None:
            return None
        shown = self.table2.report
        validation = shown if shown is not None and shown is not self.result.report else None
        details = {"athlete_id": self.context.session.athlete_id,
                   "segment": self.context.session.segment_label,
                   "unit_id": self.context.session.unit_id}
        try:
            written = write_report(path, ReportInputs(self.result, validation, details,
                                                      list(self.saved)))
        except OSError as exc:
            self.context.messages.show_message(f"the report could not be written ({exc}): "
                                               "choose another folder", "error")
            return None
        log.info("report written to %s", written)
        return written

    def _save_report_dialog(self) -> None:
        if self.result is None:
            return
        stem = Path(self.result.recording.name).name.split(".")[0]
        path, _ = QFileDialog.getSaveFileName(self, "Save the session report",
                                              f"{stem}-report.pdf", "PDF (*.pdf)")
        if path:
            self.save_report(path)

    def leaving(self) -> None:
        self.play.setChecked(False)

    # -- export -------------------------------------------------------------------------------
    def profile_documents(self, methods: list[str] | None = None) -> dict[str, dict]:
        """Profile documents (CONTRACTS.md 3) by method id, built by the session from the
        recording's metadata (the same documents the command line writes)."""
        if methods is None:
            methods = (list(self.result.calibrations) if self.all_methods.isChecked()
                       else [self.method.currentData()])
        return {m: self.result.session.profile(m) for m in methods}

    def save_profiles(self, directory: Path | None = None) -> list[Path]:
        """Save the chosen profile(s) to the library, or to ``directory``."""
        if self.result is None:
            return []
        documents = self.profile_documents()
        poor = [m for m, doc in documents.items() if doc["quality"].get("verdict") == "fail"]
        if poor and not self.confirm_poor(poor_profiles_text(self.result.session, poor)):
            return []
        try:
            paths = [library.save_to_library(doc) if directory is None else
                     write_profile(doc, directory / library.profile_path(doc, directory).name)
                     for doc in documents.values()]
        except (InputError, OSError) as exc:
            self.context.messages.show_message(f"the profile could not be saved ({exc}): "
                                               "choose another folder", "error")
            return []
        self.saved += [p for p in paths if p not in self.saved]
        where = "the library" if directory is None else directory.name
        self.saved_label.setText(f"saved {len(paths)} to {where}" if paths else "")
        self.saved_label.setToolTip("\n".join(str(p) for p in paths))
        log.info("saved %s", ", ".join(map(str, paths)))
        return paths

    def confirm_poor(self, text: str) -> bool:
        """Ask before exporting a calibration whose quality verdict is fail
        (:func:`poor_profiles_text`)."""
        answer = QMessageBox.warning(
            self, "Save a profile that failed its quality checks?", text,
            QMessageBox.StandardButton.Yes | QMessageBox.StandardButton.No,
            QMessageBox.StandardButton.No)
        return answer == QMessageBox.StandardButton.Yes

    def _save_as_dialog(self) -> None:
        """One profile: a file name; all methods: a folder."""
        if self.result is None:
            return
        if self.all_methods.isChecked():
            folder = QFileDialog.getExistingDirectory(self, "Save the profiles in")
            if folder:
                self.save_profiles(Path(folder))
            return
        doc = self.result.session.profile(self.method.currentData())
        suggested = library.profile_path(doc, Path.home()).name
        path, _ = QFileDialog.getSaveFileName(self, "Save the profile as", suggested,
                                              "Profiles (*.json)")
        if path:
            self._write_file(doc, Path(path))

    def _write_file(self, doc: dict, path: Path) -> None:
        try:
            write_profile(doc, path)
        except InputError as exc:
            self.context.messages.show_message(str(exc), "error")
            return
        self.saved.append(path)
        self.saved_label.setText(f"saved {path.name}")
        self.saved_label.setToolTip(str(path))
