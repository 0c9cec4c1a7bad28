"""One status card per unit of the set: stream rate, losses, a live trace, rotation per body
axis, field-direction coverage, readiness, and a button that connects the unit again after it
went away. Cards are refreshed by the set window's display timer (never per sample) and only
touch a label when its text changes.

The rotation bars are progress bars in the palette's own colours (no red, green and blue fill:
red reads as an error), each naming its axis in its text, readable in dark and light themes;
the trace grows with the card, so that cards fill the page they are on."""

from __future__ import annotations

import numpy as np
from PySide6.QtCore import QPointF, Qt, Signal
from PySide6.QtGui import QFont, QPainter, QPalette, QPen, QPolygonF
from PySide6.QtWidgets import (
    QFrame,
    QGridLayout,
    QLabel,
    QProgressBar,
    QPushButton,
    QSizePolicy,
    QWidget,
)

from magcal.guidance import Guidance

from ..widgets.badge import Badge
from ..widgets.coverage import CoverageView
from ..widgets.theme import palette_colour

TRACE_SECONDS = 4.0
TRACE_POINTS = 160


class Trace(QWidget):
    """The gyro's magnitude over the last seconds: shows at a glance which units move."""

    def __init__(self, parent=None):
        super().__init__(parent)
        self.values = np.zeros(0)
        self.frames = 0  # paints (the benchmark's GUI frame rate)
        self.setMinimumHeight(28)
        self.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Expanding)

    def set_values(self, values: np.ndarray) -> None:
        if len(values) > TRACE_POINTS:  # peak-keeping decimation, as pyqtgraph's 'peak'
            cut = len(values) // TRACE_POINTS * TRACE_POINTS
            values = values[-cut:].reshape(TRACE_POINTS, -1).max(axis=1)
        self.values = values
        self.update()

    def paintEvent(self, event) -> None:
        self.frames += 1
        painter = QPainter(self)
        painter.fillRect(self.rect(), palette_colour(QPalette.ColorRole.Base))
        if len(self.values) > 1:
            top = max(3.0, float(self.values.max()))  # rad/s; quiet units stay flat
            x = np.linspace(0, self.width() - 1, len(self.values))
            y = (self.height() - 2) * (1 - np.clip(self.values / top, 0, 1)) + 1
            painter.setPen(QPen(palette_colour(QPalette.ColorRole.Highlight), 1.2))
            painter.drawPolyline(QPolygonF([QPointF(a, b) for a, b in zip(x, y, strict=True)]))
        painter.end()


def _bar(text: str) -> QProgressBar:
    bar = QProgressBar(maximum=100, value=0, format=text, textVisible=True)
    bar.setMaximumHeight(bar.fontMetrics().height() + 6)
    return bar


class UnitCard(QFrame):
    """A framed card; its title is a word-wrapped label (a group box's title would set the
    card's least width: three cards would not fit side by side at 1024 pixels)."""

    reconnect_requested = Signal()

    def __init__(self, title: str, parent=None):
        super().__init__(parent)
        self.setFrameShape(QFrame.Shape.StyledPanel)
        self.heading = QLabel(title, wordWrap=True)
        bold = QFont(self.heading.font())
        bold.setBold(True)
        self.heading.setFont(bold)
        self.rate = Badge("- Hz", widest="0000 Hz")
        self.losses = Badge("lost 0", widest="lost 0000")
        self.samples = Badge("0 s", widest="000 s")
        self.samples.setToolTip("seconds recorded")
        self.trace = Trace()
        # value 0, not Qt's "no value yet": the labels show before the motion starts
        self.axes = [_bar(f"rotation about body {a}: %p %") for a in "xyz"]
        self.coverage = _bar("coverage %p %")
        self.directions = CoverageView()  # which field directions the motion reached
        self.directions.setMinimumSize(150, 80)
        self.readiness = Badge("not recording", widest="disconnected, kept on disk")
        self.reconnect = QPushButton("Reconnect", toolTip="Connect this unit again (cable or "
                                     "power back); the other units go on")
        self.reconnect.clicked.connect(self.reconnect_requested)
        self.reconnect.hide()
        self.reason = QLabel(wordWrap=True)
        font = self.reason.font()
        font.setPointSizeF(font.pointSizeF() * 0.9)
        self.reason.setFont(font)
        grid = QGridLayout(self)
        grid.setContentsMargins(4, 4, 4, 4)
        grid.setSpacing(3)
        rows = [self.heading, (self.rate, self.losses, self.samples), self.trace, *self.axes,
                self.coverage, self.directions, self.readiness, self.reconnect, self.reason]
        for row, widgets in enumerate(rows):
            if isinstance(widgets, tuple):
                for column, widget in enumerate(widgets):
                    grid.addWidget(widget, row, column)
            else:
                left = widgets in (self.readiness, self.reconnect)
                grid.addWidget(widgets, row, 0, 1, 3,
                               Qt.AlignmentFlag.AlignLeft if left else Qt.AlignmentFlag(0))
        # the trace and the directions take the height the card gets
        grid.setRowStretch(rows.index(self.trace), 2)
        grid.setRowStretch(rows.index(self.directions), 3)
        self._shown: dict[str, object] = {}

    def _changed(self, key: str, value) -> bool:
        if self._shown.get(key) == value:
            return False
        self._shown[key] = value
        return True

    def show_stream(self, rate_hz: float, losses: int, seconds: float, connected: bool) -> None:
        rate = f"{rate_hz:.0f} Hz" if connected else "- Hz"
        if self._changed("rate", rate):
            self.rate.set(rate, "ok" if connected and rate_hz > 0 else "fail")
        if self._changed("losses", losses):
            self.losses.set(f"lost {losses}", "fail" if losses else "ok")
        text = f"{seconds:.0f} s"
        if self._changed("seconds", text):
            self.samples.set(text, "idle")

    def show_identity(self, unit_id: str, segment: str, said_id: str) -> None:
        """The title; a unit that says it is another one is named (listed or strapped on
        the wrong segment?)."""
        title = f"{unit_id}: {segment}" + (f" \u2014 the unit says it is {said_id}!"
                                           if said_id else "")
        if self._changed("title", title):
            self.heading.setText(title)
            self.setToolTip(f"listed as {unit_id}, but the unit identifies itself as "
                            f"{said_id}: check the list and the straps" if said_id else "")

    def show_guidance(self, guidance: Guidance | None, has_fit: bool) -> None:
        if not self._changed("guidance", id(guidance)) or guidance is None:
            return
        for bar, fraction, degrees in zip(self.axes, guidance.rotation_fraction,
                                          guidance.rotation_deg, strict=True):
            bar.setValue(int(100 * fraction))
            bar.setToolTip(f"{degrees:.0f} deg")
        self.coverage.setValue(int(guidance.covered_percent) if has_fit else 0)
        self.directions.set_counts(guidance.coverage)
        self.coverage.setFormat("coverage %p %" if has_fit else "coverage: after method 1")
        self.reason.setText("" if guidance.can_calibrate else guidance.reason)
        self.reason.setToolTip(guidance.reason)

    def show_state(self, text: str, state: str, can_reconnect: bool = False) -> None:
        if self._changed("state", (text, state)):
            self.readiness.set(text, state)
        self.reconnect.setVisible(can_reconnect)

    def title(self) -> str:
        return self.heading.text()

    def reset(self) -> None:
        self._shown.clear()
        for bar in (*self.axes, self.coverage):
            bar.setValue(0)
        self.directions.set_counts(self.directions.counts * 0)
        self.reason.clear()
