"""The profile library: profiles per sensor unit and date; open, compare, delete."""

from __future__ import annotations

import json

from PySide6.QtCore import QSize, Qt, Signal
from PySide6.QtGui import QFontDatabase
from PySide6.QtWidgets import (
    QHBoxLayout,
    QMessageBox,
    QPlainTextEdit,
    QPushButton,
    QSplitter,
    QTreeWidget,
    QTreeWidgetItem,
    QVBoxLayout,
    QWidget,
)

from magcal import library

CELL = 10  # characters per compared value (a space before each, never two values run together)
COMPARED = (("sensitivity", "sensitivity"), ("offset", "offset"),
            ("alignment_zyz_deg", "alignment ZYZ (deg)"))


def describe(doc: dict) -> str:
    """A profile in a few readable lines."""
    cal, sigma = doc["calibration"], doc.get("uncertainty", {})
    lines = [f"method {doc['method']}, created {doc['created_utc']} by {doc['software']}",
             f"sensor {json.dumps(doc.get('sensor', {}))}",
             f"subject {json.dumps(doc.get('subject', {}))}"]
    for key, label in COMPARED:
        if key in cal:
            values = ", ".join(f"{v:.4g}" for v in cal[key])
            lines.append(f"{label}: {values}" + (
                f"  (1 sigma {', '.join(f'{s:.2g}' for s in sigma[key])})" if key in sigma
                else ""))
    quality = doc.get("quality", {})
    if quality:
        lines.append(f"quality: residual {100 * quality.get('residual_rms', float('nan')):.2f} %"
                     f", gaps {quality.get('gaps_percent', float('nan')):.0f} %")
    return "\n".join(lines)


def _when(doc: dict) -> str:
    """'2026-12-15 11:44' (UTC): minutes are enough to tell a session's profiles apart."""
    return doc.get("created_utc", "")[:16].replace("T", " ")


def compare(docs: list[dict]) -> str:
    """The profiles side by side, one column each (A, B, ...), one row per axis: narrow
    enough for the library dock, never wrapped."""
    letters = "ABCDEFGH"[:len(docs)]
    lines = [f"{letter}: {doc['method']}, {_when(doc)} UTC"
             for letter, doc in zip(letters, docs, strict=True)]
    header = "".join(f"{letter:>{CELL}}" for letter in letters)
    if len(docs) == 2:
        header += f"{'B - A':>{CELL}}"
    for key, label in COMPARED:
        rows = [d["calibration"].get(key) for d in docs]
        if any(r is None for r in rows):
            continue
        lines += ["", label, f"{'':6}{header}"]
        for axis, values in enumerate(zip(*rows, strict=True)):
            name = "xyz"[axis] if key != "alignment_zyz_deg" else ("psi", "theta", "phi")[axis]
            cells = "".join(f" {v:>{CELL - 1}.5g}" for v in values)
            if len(values) == 2:
                cells += f" {values[1] - values[0]:>{CELL - 1}.4g}"
            lines.append(f"{name:<6}{cells}")
    return "\n".join(lines)


class LibraryView(QWidget):
    width_wanted = Signal(int)  # the view's width that shows a comparison whole

    def __init__(self, messages, parent=None):
        super().__init__(parent)
        self.messages = messages
        self.wanted_width = 0
        self.tree = QTreeWidget()
        # Two columns fit the dock beside the pages; who and where are in each row's tooltip
        # and the details (four columns ran off the side at 1280x800).
        self.tree.setHeaderLabels(["unit / date (UTC)", "method"])
        self.tree.setSelectionMode(QTreeWidget.SelectionMode.ExtendedSelection)
        self.tree.itemSelectionChanged.connect(self.show_selection)
        self.details = QPlainTextEdit(readOnly=True)
        self.details.setFont(QFontDatabase.systemFont(QFontDatabase.SystemFont.FixedFont))
        buttons = QHBoxLayout()
        for text, slot in (("Refresh", self.refresh), ("Delete...", self.delete_selected)):
            button = QPushButton(text)
            button.clicked.connect(slot)
            buttons.addWidget(button)
        buttons.addStretch(1)
        splitter = QSplitter(Qt.Orientation.Vertical)
        splitter.addWidget(self.tree)
        splitter.addWidget(self.details)
        layout = QVBoxLayout(self)
        layout.addWidget(splitter, 1)
        layout.addLayout(buttons)
        self.refresh()

    def refresh(self) -> None:
        self.tree.clear()
        for unit, entries in library.list_library().items():
            top = QTreeWidgetItem([unit])
            for entry in entries:
                item = QTreeWidgetItem([entry.created_utc[:16].replace("T", " ") or
                                        entry.path.name, entry.method or "unreadable"])
                item.setData(0, Qt.ItemDataRole.UserRole, entry)
                top.addChild(item)
            self.tree.addTopLevelItem(top)
        self.tree.expandAll()
        for column in range(self.tree.columnCount()):
            self.tree.resizeColumnToContents(column)
        for index in range(self.tree.topLevelItemCount()):
            unit = self.tree.topLevelItem(index)
            for child in range(unit.childCount()):
                item = unit.child(child)
                entry = item.data(0, Qt.ItemDataRole.UserRole)
                who = ", ".join(f"{k} {v}" for k, v in (("athlete", entry.athlete_id),
                                                        ("segment", entry.segment)) if v)
                for column in range(self.tree.columnCount()):
                    item.setToolTip(column, f"{entry.path}\n{who}" if who else str(entry.path))

    def entries(self) -> list[library.LibraryEntry]:
        return [e for e in (i.data(0, Qt.ItemDataRole.UserRole)
                            for i in self.tree.selectedItems()) if e is not None]

    def show_selection(self) -> None:
        entries = self.entries()
        broken = [e for e in entries if e.error]
        if broken:
            self.show_text(broken[0].error)
        elif len(entries) == 1:
            self.show_text(f"{entries[0].path}\n{describe(entries[0].doc)}")
        elif entries:
            self.show_text(compare([e.doc for e in entries]), columns=True)
        else:
            self.show_text("")

    def show_text(self, text: str, columns: bool = False) -> None:
        """Prose wraps at the dock's width; columns of numbers are never wrapped into a heap:
        :attr:`wanted_width` is the width their longest line needs (it ran off the side at
        1280 px), asked of the window by :attr:`width_wanted` (a minimum width widened a
        1024 px window instead)."""
        self.details.setLineWrapMode(QPlainTextEdit.LineWrapMode.NoWrap if columns else
                                     QPlainTextEdit.LineWrapMode.WidgetWidth)
        self.details.setPlainText(text)
        longest = max((self.details.fontMetrics().horizontalAdvance(line)
                       for line in text.splitlines()), default=0) if columns else 0
        frame = 2 * (self.details.frameWidth() + self.details.document().documentMargin()) + \
            self.details.verticalScrollBar().sizeHint().width()
        margins = self.layout().contentsMargins()
        self.wanted_width = (int(longest + frame) + 2 + margins.left() + margins.right()
                             if columns else 0)
        self.updateGeometry()
        if columns:
            self.width_wanted.emit(self.wanted_width)

    def sizeHint(self) -> QSize:
        hint = super().sizeHint()
        return QSize(max(hint.width(), self.wanted_width), hint.height())

    def delete_selected(self) -> None:
        entries = self.entries()
        if not entries:
            return
        answer = QMessageBox.question(
            self, "Delete profiles", f"Delete {len(entries)} profile(s) from the library? "
            "This cannot be undone.")
        if answer != QMessageBox.StandardButton.Yes:
            return
        for entry in entries:
            library.delete_entry(entry)
        self.messages.show_message(f"deleted {len(entries)} profile(s)", "info")
        self.refresh()
