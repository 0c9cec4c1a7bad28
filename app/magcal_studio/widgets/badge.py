"""A small status badge: text with an outline in the state's colour.

``widest`` is the longest text the badge will show: its width is reserved, so that a count
that grows neither gets clipped nor pushes the badges beside it around.
"""

from __future__ import annotations

from PySide6.QtCore import Qt
from PySide6.QtWidgets import QLabel

from .theme import state_colour


class Badge(QLabel):
    def __init__(self, text: str = "", state: str = "idle", widest: str = "", parent=None):
        super().__init__(parent)
        self.state = ""
        self.setAlignment(Qt.AlignmentFlag.AlignCenter)
        if widest:  # measured with the style sheet on: its padding and border count
            self.set(widest, state)
            self.setMinimumWidth(self.sizeHint().width())
        self.set(text, state)

    def set(self, text: str, state: str = "idle") -> None:
        self.setText(text)
        if state != self.state:
            colour = state_colour(state).name()
            self.setStyleSheet(f"QLabel {{ border: 1px solid {colour}; color: {colour}; "
                               "border-radius: 8px; padding: 1px 8px; }")
            self.state = state
