"""Tables the operator can sort and copy: the paper's Table 2 and the reference-free
consistency numbers of a :class:`magcal.validation.ValidationReport`, definitions as header
tooltips and a footnote."""

from __future__ import annotations

import math

from PySide6.QtCore import Qt
from PySide6.QtGui import QGuiApplication, QKeySequence
from PySide6.QtWidgets import (
    QAbstractItemView,
    QHeaderView,
    QLabel,
    QTableWidget,
    QTableWidgetItem,
    QVBoxLayout,
    QWidget,
)

TABLE2_COLUMNS = (
    ("estimator", "Posture estimator: gyro integration only, fusion without calibration, or "
                  "fusion with the magnetometer calibrated by one method"),
    ("heading RMSE (deg)", "RMS of the heading error 2 atan(|z/w|) of q_err = q_est q_ref^-1 "
                           "over the moving samples, after removing the constant heading "
                           "offset"),
    ("inclination RMSE (deg)", "RMS of the inclination error 2 acos(sqrt(w^2 + z^2)) of q_err "
                               "over the moving samples"),
    ("offset (deg)", "The constant heading offset removed: circular mean of the heading error "
                     "(magnetic north versus the reference's x axis)"))
CONSISTENCY_COLUMNS = (
    ("magnetometer input", "Raw magnetometer, or calibrated by one method"),
    ("|m| spread (%)", "std |m| / mean |m| of the (calibrated) field over the whole recording: "
                       "a good calibration makes the field norm constant"),
    ("dip mean (deg)", "Mean angle of the field below the horizontal (from gravity) during "
                       "still periods"),
    ("dip spread (deg)", "Standard deviation of that dip angle during still periods: a good "
                         "calibration makes it small"),
    ("still samples", "Samples with averaged rate < 0.05 rad/s and |acc| within 0.3 m/s^2 of "
                      "g, used for the dip"))


class _NumberItem(QTableWidgetItem):
    """A cell shown with fixed decimals, sorted by its value (NaN last)."""

    def __init__(self, value: float, decimals: int):
        text = "n/a" if not math.isfinite(value) else f"{value:.{decimals}f}"
        super().__init__(text)
        self.value = value
        self.setTextAlignment(Qt.AlignmentFlag.AlignRight | Qt.AlignmentFlag.AlignVCenter)

    def __lt__(self, other) -> bool:
        if isinstance(other, _NumberItem):
            key = lambda v: (not math.isfinite(v), v if math.isfinite(v) else 0.0)  # noqa
            return key(self.value) < key(other.value)
        return super().__lt__(other)


class CopyableTable(QTableWidget):
    """Read-only, sortable; Ctrl+C copies the selected cells as tab-separated text (with
    the column names), ready to paste into a spreadsheet."""

    def __init__(self, columns, parent=None):
        super().__init__(0, len(columns), parent)
        self.setHorizontalHeaderLabels([name for name, _ in columns])
        for index, (_, tip) in enumerate(columns):
            self.horizontalHeaderItem(index).setToolTip(tip)
        self.setEditTriggers(QAbstractItemView.EditTrigger.NoEditTriggers)
        self.setSelectionMode(QAbstractItemView.SelectionMode.ExtendedSelection)
        self.verticalHeader().setVisible(False)
        header = self.horizontalHeader()
        header.setSectionResizeMode(QHeaderView.ResizeMode.ResizeToContents)
        header.setSectionResizeMode(0, QHeaderView.ResizeMode.Stretch)
        header.setSortIndicator(-1, Qt.SortOrder.AscendingOrder)  # the report's order first
        self.setSortingEnabled(True)

    def set_rows(self, rows: list[list]) -> None:
        """Rows of a text first cell and (value, decimals) numbers."""
        self.setSortingEnabled(False)
        self.setRowCount(len(rows))
        for r, row in enumerate(rows):
            self.setItem(r, 0, QTableWidgetItem(str(row[0])))
            for c, (value, decimals) in enumerate(row[1:], 1):
                self.setItem(r, c, _NumberItem(float(value), decimals))
        self.horizontalHeader().setSortIndicator(-1, Qt.SortOrder.AscendingOrder)
        self.setSortingEnabled(True)

    def selected_text(self) -> str:
        cells = self.selectedIndexes() or [self.model().index(r, c) for r in
                                           range(self.rowCount())
                                           for c in range(self.columnCount())]
        rows = sorted({i.row() for i in cells})
        columns = sorted({i.column() for i in cells})
        chosen = {(i.row(), i.column()) for i in cells}
        lines = ["\t".join(self.horizontalHeaderItem(c).text() for c in columns)]
        for r in rows:
            lines.append("\t".join(self.item(r, c).text() if (r, c) in chosen and self.item(r, c)
                                   else "" for c in columns))
        return "\n".join(lines)

    def keyPressEvent(self, event) -> None:
        if event.matches(QKeySequence.StandardKey.Copy):
            QGuiApplication.clipboard().setText(self.selected_text())
            return
        super().keyPressEvent(event)

    def cell_texts(self, column: int) -> list[str]:
        return [self.item(r, column).text() for r in range(self.rowCount())]


class ValidationTables(QWidget):
    """Table 2 (when the recording has a reference) above the consistency numbers."""

    def __init__(self, parent=None):
        super().__init__(parent)
        self.title = QLabel(wordWrap=True, textInteractionFlags=Qt.TextSelectableByMouse)
        self.table2 = CopyableTable(TABLE2_COLUMNS)
        self.table2_label = QLabel("<b>Table 2</b>: posture error against the reference")
        self.consistency = CopyableTable(CONSISTENCY_COLUMNS)
        self.footnote = QLabel(wordWrap=True, textInteractionFlags=Qt.TextSelectableByMouse)
        layout = QVBoxLayout(self)
        layout.addWidget(self.title)
        layout.addWidget(self.table2_label)
        layout.addWidget(self.table2, 3)
        layout.addWidget(QLabel("<b>Reference-free consistency</b> (calibrated field; still "
                                "periods for the dip)"))
        layout.addWidget(self.consistency, 2)
        layout.addWidget(self.footnote)
        self.report = None

    def show_report(self, report) -> None:
        self.report = report
        if report is None:
            self.title.clear()
            self.table2.set_rows([])
            self.consistency.set_rows([])
            self.footnote.clear()
            return
        self.title.setText(f"{report.recording}: {report.samples} samples, "
                           f"{report.moving_samples} moving samples scored, reference "
                           f"{report.reference or 'none'}")
        self.table2.set_rows([[r.name, (r.heading_rmse_deg, 2), (r.inclination_rmse_deg, 2),
                               (r.heading_offset_deg, 1)] for r in report.rows])
        self.table2.setVisible(bool(report.rows))
        self.table2_label.setVisible(bool(report.rows))
        self.consistency.set_rows([[c.name, (c.field_norm_spread_pct, 2), (c.dip_mean_deg, 2),
                                    (c.dip_spread_deg, 2), (c.still_samples, 0)]
                                   for c in report.consistency])
        self.footnote.setText(" ".join(line.strip() for line in report.notes
                                       if not line.startswith("  ") and line != "Settings:"))
        self.footnote.setToolTip("\n".join(report.notes))
