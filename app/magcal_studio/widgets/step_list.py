"""The wizard's step list, exactly as wide as its longest step in whatever font it gets, and
its page stack, as small as the page it shows."""

from __future__ import annotations

from PySide6.QtCore import QSize, Qt
from PySide6.QtWidgets import QListWidget, QSizePolicy, QStackedWidget

SPACING_PX = 3
MARGIN_PX = 8  # beside the longest step, so that it does not touch the frame


class StepList(QListWidget):
    """Compact (:meth:`set_compact`), it shows each step's number only, its name in the
    tooltip: room for the library dock beside the pages of a narrow window."""

    def __init__(self, steps: list[str], parent=None):
        super().__init__(parent)
        self.steps = list(steps)
        self.compact = False
        self.addItems(steps)
        self.setSpacing(SPACING_PX)
        self.setHorizontalScrollBarPolicy(Qt.ScrollBarPolicy.ScrollBarAlwaysOff)
        self.setSizePolicy(QSizePolicy.Policy.Fixed, QSizePolicy.Policy.Expanding)

    def sizeHint(self) -> QSize:
        """Asked again by the layout whenever the font or style changes."""
        width = self.sizeHintForColumn(0) + 2 * (SPACING_PX + self.frameWidth()) + MARGIN_PX
        return QSize(width, super().sizeHint().height())

    def set_compact(self, compact: bool) -> bool:
        """True when it changed."""
        if compact == self.compact:
            return False
        self.compact = compact
        for row, step in enumerate(self.steps):
            item = self.item(row)
            item.setText(step.split(" ", 1)[0] if compact else step)  # "1." of "1. Connect"
            item.setToolTip(step if compact else "")
        self.updateGeometry()
        return True

    def full_width(self) -> int:
        """The width it takes with every step's name shown."""
        if not self.compact:
            return self.sizeHint().width()
        longest = max(self.fontMetrics().horizontalAdvance(step) for step in self.steps)
        return longest + 2 * (SPACING_PX + self.frameWidth()) + MARGIN_PX + 8


class PageStack(QStackedWidget):
    """Sized by the page shown: a QStackedWidget asks for its widest page's width on every
    page, which widened a 1024 px window by the library dock's width beside a narrow page."""

    def __init__(self, parent=None):
        super().__init__(parent)
        self.currentChanged.connect(self.updateGeometry)

    def sizeHint(self) -> QSize:
        page = self.currentWidget()
        return page.sizeHint() if page else super().sizeHint()

    def minimumSizeHint(self) -> QSize:
        page = self.currentWidget()
        return page.minimumSizeHint() if page else super().minimumSizeHint()
