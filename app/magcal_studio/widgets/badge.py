"""A small status badge: text with an outline in the state's colour."""

from __future__ import annotations

from PySide6.QtWidgets import QLabel

from .theme import state_colour


class Badge(QLabel):
    def __init__(self, text: str = "", state: str = "idle", parent=None):
        super().__init__(parent)
        self.state = ""
        self.set(text, state)

    def set(self, text: str, state: str = "idle") -> None:
        self.setText(text)
        if state != self.state:
            colour = state_colour(state).name()
            self.setStyleSheet(f"QLabel {{ border: 1px solid {colour}; color: {colour}; "
                               "border-radius: 8px; padding: 1px 8px; }")
            self.state = state
