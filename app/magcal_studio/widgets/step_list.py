"""The wizard's step list: exactly as wide as its longest step, in whatever font it gets."""

from __future__ import annotations

from PySide6.QtCore import QSize, Qt
from PySide6.QtWidgets import QListWidget, QSizePolicy

SPACING_PX = 3
MARGIN_PX = 8  # beside the longest step, so that it does not touch the frame


class StepList(QListWidget):
    def __init__(self, steps: list[str], parent=None):
        super().__init__(parent)
        self.addItems(steps)
        self.setSpacing(SPACING_PX)
        self.setHorizontalScrollBarPolicy(Qt.ScrollBarPolicy.ScrollBarAlwaysOff)
        self.setSizePolicy(QSizePolicy.Policy.Fixed, QSizePolicy.Policy.Expanding)

    def sizeHint(self) -> QSize:
        """Asked again by the layout whenever the font or style changes."""
        width = self.sizeHintForColumn(0) + 2 * (SPACING_PX + self.frameWidth()) + MARGIN_PX
        return QSize(width, super().sizeHint().height())
