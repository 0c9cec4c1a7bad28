"""The log view: a logging handler feeding a read-only text view, from any thread."""

from __future__ import annotations

import logging

from PySide6.QtCore import QObject, Signal
from PySide6.QtWidgets import QPlainTextEdit

MAX_LINES = 5000


class _Relay(QObject):
    line = Signal(str)


class QtLogHandler(logging.Handler):
    """Formats records and hands them to the GUI thread through a queued signal."""

    def __init__(self):
        super().__init__()
        self.relay = _Relay()
        self.setFormatter(logging.Formatter("%(asctime)s %(levelname)-7s %(message)s",
                                            "%H:%M:%S"))

    def emit(self, record: logging.LogRecord) -> None:
        self.relay.line.emit(self.format(record))


class LogView(QPlainTextEdit):
    def __init__(self, handler: QtLogHandler, parent=None):
        super().__init__(parent)
        self.setReadOnly(True)
        self.setMaximumBlockCount(MAX_LINES)
        handler.relay.line.connect(self.appendPlainText)
