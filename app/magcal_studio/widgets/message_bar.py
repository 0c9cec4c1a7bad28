"""Non-modal messages at the top of the window: one sentence naming cause and remedy."""

from __future__ import annotations

import logging

from PySide6.QtCore import Qt
from PySide6.QtWidgets import QFrame, QHBoxLayout, QLabel, QToolButton

from .theme import state_colour

log = logging.getLogger("magcal_studio")
LEVELS = {"info": logging.INFO, "warn": logging.WARNING, "error": logging.ERROR}


class MessageBar(QFrame):
    def __init__(self, parent=None):
        super().__init__(parent)
        self.setFrameShape(QFrame.Shape.StyledPanel)
        self.label = QLabel(wordWrap=True, textInteractionFlags=Qt.TextSelectableByMouse)
        close = QToolButton(text="\u2715", autoRaise=True, toolTip="Dismiss")
        close.clicked.connect(self.hide)
        layout = QHBoxLayout(self)
        layout.setContentsMargins(8, 4, 4, 4)
        layout.addWidget(self.label, 1)
        layout.addWidget(close)
        self.level = ""
        self.hide()

    def show_message(self, text: str, level: str = "error") -> None:
        log.log(LEVELS[level], text)
        colour = state_colour({"info": "ok"}.get(level, level)).name()
        self.setStyleSheet(f"MessageBar {{ border: 1px solid {colour}; border-left: 6px solid "
                           f"{colour}; }}")
        self.level = level
        self.label.setText(text)
        self.show()

    @property
    def text(self) -> str:
        return self.label.text() if self.isVisible() else ""
