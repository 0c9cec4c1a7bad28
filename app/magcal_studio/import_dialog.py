"""File > Import: lab exports (Xsens MT Manager, APDM, delimited text) to recordings.

The dialog only collects choices; :func:`magcal.formats.importer.import_files` (the same
code as ``magcal import``) reads, checks and writes, on a worker. Afterwards the imported
recordings are listed and one can be opened for an offline session.

The segment is chosen in the session page's field (:class:`~.widgets.segment_picture.
SegmentField`: OpenSim's body names with the operator's words beside them); for a take of
several units, "Add" puts ``UNIT=BODY`` into the per-unit list, as ``magcal import --segment``
takes it (free text there is named by :func:`magcal.segments.column_label`'s rule).
"""

from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import Signal
from PySide6.QtWidgets import (
    QComboBox,
    QDialog,
    QDialogButtonBox,
    QFileDialog,
    QFormLayout,
    QHBoxLayout,
    QLabel,
    QLineEdit,
    QListWidget,
    QPushButton,
    QVBoxLayout,
    QWidget,
)

from magcal.formats.importer import import_files

from .widgets.segment_picture import SegmentField

FORMATS = (("xsens", "Xsens MT Manager export (.txt)"),
           ("apdm", "APDM export (.csv): one recording per sensor"),
           ("columns", "Delimited text with a column map (.csv, .txt)"))
DELIMITERS = (("", "from the header"), ("comma", "comma"), ("semicolon", "semicolon"),
              ("tab", "tab"))
NOT_GIVEN = "not given (the export's own, or the list below)"
MAP_HINT = "time=t:ms,gyr=gx,gy,gz:deg/s,acc=ax,ay,az:g,mag=mx,my,mz:uT  (or a .json file)"


def import_job(files, source_format, folder, column_map, delimiter, segments, rate_hz,
               progress, cancelled) -> list[tuple[str, str]]:
    """(recording path, what the import did) per recording written; runs on a worker."""
    progress(5, f"reading {len(files)} file(s)")
    written = import_files(files, source_format, folder, column_map=column_map or None,
                           delimiter=delimiter or None, segments=segments, rate_hz=rate_hz)
    progress(100, "done")
    return [(str(path), result.describe()) for result, path in written]


def parse_segments(text: str) -> list[str]:
    """``pelvis`` or ``00B421AF=pelvis, 00B421E6=tibia_r`` as the CLI's --segment items."""
    return [item.strip() for item in text.replace(";", ",").split(",") if item.strip()]


class ImportDialog(QDialog):
    open_requested = Signal(str)

    def __init__(self, jobs, parent: QWidget | None = None):
        super().__init__(parent)
        self.setWindowTitle("Import recordings")
        self.jobs = jobs
        self.outcome = ""  # "", "imported" or "failed" (tests wait on it)
        self.format = QComboBox()
        for key, label in FORMATS:
            self.format.addItem(label, key)
        self.files = QLineEdit(placeholderText="one export, or all files of a take")
        self.column_map = QLineEdit(placeholderText=MAP_HINT)
        self.delimiter = QComboBox()
        for key, label in DELIMITERS:
            self.delimiter.addItem(label, key)
        self.rate = QLineEdit(placeholderText="only for an export without a time base (Hz)")
        self.segment = SegmentField()
        self.segment.insertItem(0, NOT_GIVEN, "")
        self.segment.setCurrentIndex(0)
        self.unit = QLineEdit(placeholderText="unit id (one of a take's units)")
        self.segments = QLineEdit(placeholderText="per unit: 00B421AF=pelvis, 00B421E6=tibia_r")
        self.folder = QLineEdit(placeholderText="folder for the recordings (<unit id>.csv)")
        self.status = QLabel(wordWrap=True)
        self.written = QListWidget()
        self._build()
        self.format.currentIndexChanged.connect(self._format_changed)
        self._format_changed()

    def _build(self) -> None:
        form = QFormLayout()
        form.addRow("Format", self.format)
        form.addRow("Files", self._with_button(self.files, "Choose...", self._choose_files))
        form.addRow("Column map", self._with_button(self.column_map, "Map file...",
                                                    self._choose_map))
        form.addRow("Delimiter", self.delimiter)
        form.addRow("Update rate", self.rate)
        form.addRow("Segment", self._segment_row())
        form.addRow("Per unit", self.segments)
        form.addRow("Output folder", self._with_button(self.folder, "Choose...",
                                                       self._choose_folder))
        buttons = QDialogButtonBox()
        self.import_button = buttons.addButton("&Import", QDialogButtonBox.ButtonRole.ApplyRole)
        self.open_button = buttons.addButton("&Open selected",
                                             QDialogButtonBox.ButtonRole.AcceptRole)
        buttons.addButton(QDialogButtonBox.StandardButton.Close)
        self.import_button.clicked.connect(self.start_import)
        self.open_button.clicked.connect(self._open_selected)
        self.open_button.setEnabled(False)
        buttons.rejected.connect(self.reject)
        layout = QVBoxLayout(self)
        layout.addLayout(form)
        layout.addWidget(self.status)
        layout.addWidget(self.written, 1)
        layout.addWidget(buttons)

    def _segment_row(self) -> QWidget:
        row = QWidget()
        layout = QHBoxLayout(row)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(self.segment, 2)
        layout.addWidget(QLabel("on"))
        layout.addWidget(self.unit, 1)
        add = QPushButton("&Add", toolTip="Add this unit's segment to the per-unit list")
        add.clicked.connect(self.add_segment)
        layout.addWidget(add)
        return row

    def _chosen_segment(self) -> str:
        """``UNIT=BODY`` (a unit id typed), ``BODY`` (one export), or '' (none chosen)."""
        body, unit = self.segment.body(), self.unit.text().strip()
        return "" if not body else f"{unit}={body}" if unit else body

    def add_segment(self) -> None:
        chosen = self._chosen_segment()
        if chosen:
            self.segments.setText(", ".join(parse_segments(self.segments.text()) + [chosen]))
            self.unit.clear()
            self.segment.setCurrentIndex(0)

    def segment_items(self) -> list[str]:
        """The ``--segment`` items: the per-unit list, then the field's choice not yet added."""
        chosen = self._chosen_segment()
        return parse_segments(self.segments.text()) + ([chosen] if chosen else [])

    @staticmethod
    def _with_button(line: QLineEdit, text: str, slot) -> QWidget:
        row = QWidget()
        layout = QHBoxLayout(row)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(line, 1)
        button = QPushButton(text)
        button.clicked.connect(slot)
        layout.addWidget(button)
        return row

    def _format_changed(self) -> None:
        columns = self.format.currentData() == "columns"
        self.column_map.setEnabled(columns)
        self.delimiter.setEnabled(columns)
        self.rate.setEnabled(self.format.currentData() == "xsens")

    def _choose_files(self) -> None:
        paths, _ = QFileDialog.getOpenFileNames(self, "Exports to import", "",
                                                "Exports (*.txt *.csv *.tsv);;All files (*)")
        if paths:
            self.files.setText("; ".join(paths))
            if not self.folder.text():
                self.folder.setText(str(Path(paths[0]).parent / "imported"))

    def _choose_map(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Column map", "", "JSON (*.json)")
        if path:
            self.column_map.setText(path)

    def _choose_folder(self) -> None:
        path = QFileDialog.getExistingDirectory(self, "Output folder")
        if path:
            self.folder.setText(path)

    def file_list(self) -> list[str]:
        return [p.strip() for p in self.files.text().split(";") if p.strip()]

    def start_import(self):
        if not self.file_list() or not self.folder.text().strip():
            self._show("choose the files to import and an output folder", failed=True)
            return None
        rate = self.rate.text().strip() if self.rate.isEnabled() else ""
        try:
            rate_hz = float(rate) if rate else None
        except ValueError:
            self._show(f"update rate '{rate}' is not a number of Hz", failed=True)
            return None
        self.import_button.setEnabled(False)
        self.outcome = ""
        self._show("importing...")
        columns = self.format.currentData() == "columns"
        return self.jobs.start(
            import_job, self.file_list(), self.format.currentData(), self.folder.text().strip(),
            self.column_map.text().strip() if columns else None,
            self.delimiter.currentData() if columns else None,
            self.segment_items(), rate_hz,
            on={"finished": self._imported, "failed": self._failed})

    def _imported(self, written: list[tuple[str, str]]) -> None:
        self.import_button.setEnabled(True)
        self.written.clear()
        for path, summary in written:
            self.written.addItem(f"{path}  ({summary})")
        self.written.setCurrentRow(0)
        self.open_button.setEnabled(True)
        self._written_paths = [path for path, _ in written]
        self.outcome = "imported"
        self._show(f"imported {len(written)} recording(s); select one and open it to "
                   "calibrate offline")

    def _failed(self, message: str) -> None:
        self.import_button.setEnabled(True)
        self._show(message, failed=True)
        self.outcome = "failed"

    def _open_selected(self) -> None:
        row = self.written.currentRow()
        if row >= 0:
            self.open_requested.emit(self._written_paths[row])
            self.accept()

    def _show(self, text: str, failed: bool = False) -> None:
        self.status.setText(text)
        self.status.setProperty("failed", failed)


def show_import_dialog(window) -> ImportDialog:
    """File > Import: the dialog, opening a chosen recording in ``window``."""
    dialog = ImportDialog(window.context.jobs, window)
    dialog.open_requested.connect(window.open_recording)
    dialog.show()
    return dialog
