"""What every wizard page shares: a title, the text read aloud, and enter/leave hooks."""

from __future__ import annotations

from dataclasses import dataclass

from PySide6.QtCore import Qt, Signal
from PySide6.QtGui import QFont
from PySide6.QtWidgets import QLabel, QVBoxLayout, QWidget


@dataclass
class Context:
    """The application's shared objects, handed to every page."""

    unit: object        # unit.UnitController
    jobs: object        # workers.JobRunner
    messages: object    # widgets.message_bar.MessageBar
    session: object     # pages.session.SessionDetails (the current one)


class Page(QWidget):
    title = ""
    advance = Signal()          # the page is done: go to the next one
    go_to = Signal(str)         # jump to the page with this title

    def __init__(self, context: Context, parent=None):
        super().__init__(parent)
        self.context = context
        self.heading = QLabel(self.title)
        font = QFont(self.heading.font())
        font.setPointSizeF(font.pointSizeF() * 1.5)
        font.setBold(True)
        self.heading.setFont(font)
        self.prompt = QLabel(wordWrap=True, textInteractionFlags=Qt.TextSelectableByMouse)
        prompt_font = QFont(self.prompt.font())
        prompt_font.setPointSizeF(prompt_font.pointSizeF() * 1.2)
        self.prompt.setFont(prompt_font)
        self.body = QVBoxLayout(self)
        self.body.addWidget(self.heading)
        self.body.addWidget(self.prompt)

    def say(self, text: str) -> None:
        """The sentence the operator reads aloud now."""
        self.prompt.setText(text)

    def entered(self) -> None:
        """Called when the page becomes current."""

    def leaving(self) -> None:
        """Called when another page becomes current."""

    def ready_to_leave(self) -> str:
        """'' when Next may be pressed, else what is missing."""
        return ""
