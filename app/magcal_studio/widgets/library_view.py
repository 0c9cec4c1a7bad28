"""The profile library: profiles per sensor unit and date; open, compare, delete."""

from __future__ import annotations

import json

from PySide6.QtCore import Qt
from PySide6.QtGui import QFontDatabase
from PySide6.QtWidgets import (QHBoxLayout, QMessageBox, QPlainTextEdit, QPushButton,
                               QSplitter, QTreeWidget, QTreeWidgetItem, QVBoxLayout, QWidget)

from .. import library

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


def compare(docs: list[dict]) -> str:
    lines = []
    for key, label in COMPARED:
        rows = [d["calibration"].get(key) for d in docs]
        if any(r is None for r in rows):
            continue
        lines.append(label)
        for doc, row in zip(docs, rows):
            lines.append(f"  {doc['created_utc'][:19]} {doc['method']:>10}: "
                         + "  ".join(f"{v:10.4g}" for v in row))
        if len(rows) == 2:
            lines.append(f"  {'difference':>31}: "
                         + "  ".join(f"{b - a:10.4g}" for a, b in zip(*rows)))
    return "\n".join(lines)


class LibraryView(QWidget):
    def __init__(self, messages, parent=None):
        super().__init__(parent)
        self.messages = messages
        self.tree = QTreeWidget()
        self.tree.setHeaderLabels(["unit / date (UTC)", "athlete", "segment", "method"])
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
                item = QTreeWidgetItem([entry.created_utc[:19].replace("T", " ") or
                                        entry.path.name, entry.athlete_id, entry.segment,
                                        entry.method or "unreadable"])
                item.setData(0, Qt.ItemDataRole.UserRole, entry)
                top.addChild(item)
            self.tree.addTopLevelItem(top)
        self.tree.expandAll()
        for column in range(4):
            self.tree.resizeColumnToContents(column)

    def entries(self) -> list[library.LibraryEntry]:
        return [e for e in (i.data(0, Qt.ItemDataRole.UserRole)
                            for i in self.tree.selectedItems()) if e is not None]

    def show_selection(self) -> None:
        entries = self.entries()
        broken = [e for e in entries if e.error]
        if broken:
            self.details.setPlainText(broken[0].error)
        elif len(entries) == 1:
            self.details.setPlainText(f"{entries[0].path}\n{describe(entries[0].doc)}")
        elif entries:
            self.details.setPlainText(compare([e.doc for e in entries]))
        else:
            self.details.clear()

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
