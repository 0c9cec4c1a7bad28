"""One status card per unit of the set: stream rate, losses, a live trace, rotation per body
axis, field-direction coverage and readiness. Cards are refreshed by the set window's display
timer (never per sample) and only touch a label when its text changes."""

from __future__ import annotations

import numpy as np
from PySide6.QtCore import QPointF, Qt
from PySide6.QtGui import QPainter, QPalette, QPen, QPolygonF
from PySide6.QtWidgets import QGridLayout, QGroupBox, QLabel, QProgressBar, QSizePolicy, QWidget

from magcal.guidance import Guidance

from ..widgets.badge import Badge
from ..widgets.theme import AXIS_PENS, palette_colour

TRACE_SECONDS = 4.0
TRACE_POINTS = 160


class Trace(QWidget):
    """The gyro's magnitude over the last seconds: shows at a glance which units move."""

    def __init__(self, parent=None):
        super().__init__(parent)
        self.values = np.zeros(0)
        self.frames = 0  # paints (the benchmark's GUI frame rate)
        self.setMinimumHeight(28)
        self.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Fixed)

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


class UnitCard(QGroupBox):
    def __init__(self, title: str, parent=None):
        super().__init__(title, parent)
        self.rate = Badge("- Hz", widest="0000 Hz")
        self.losses = Badge("lost 0", widest="lost 00000")
        self.samples = Badge("0 s", widest="000 s")
        self.trace = Trace()
        # value 0, not Qt's "no value yet": the labels show before the motion starts
        self.axes = [QProgressBar(maximum=100, value=0, format=f"rotation {a} %p %",
                                  textVisible=True) for a in "xyz"]
        for bar, colour in zip(self.axes, AXIS_PENS, strict=True):
            bar.setStyleSheet(f"QProgressBar::chunk {{ background: {colour}; }}")
            bar.setMaximumHeight(bar.fontMetrics().height() + 4)
        self.coverage = QProgressBar(maximum=100, value=0, format="coverage %p %")
        self.coverage.setMaximumHeight(self.coverage.fontMetrics().height() + 4)
        self.readiness = Badge("not recording", widest="disconnected, kept on disk")
        self.reason = QLabel(wordWrap=True)
        font = self.reason.font()
        font.setPointSizeF(font.pointSizeF() * 0.9)
        self.reason.setFont(font)
        grid = QGridLayout(self)
        grid.setContentsMargins(6, 4, 6, 6)
        grid.setVerticalSpacing(3)
        grid.addWidget(self.rate, 0, 0)
        grid.addWidget(self.losses, 0, 1)
        grid.addWidget(self.samples, 0, 2)
        grid.addWidget(self.trace, 1, 0, 1, 3)
        for row, bar in enumerate(self.axes, 2):
            grid.addWidget(bar, row, 0, 1, 3)
        grid.addWidget(self.coverage, 5, 0, 1, 3)
        grid.addWidget(self.readiness, 6, 0, 1, 3, Qt.AlignmentFlag.AlignLeft)
        grid.addWidget(self.reason, 7, 0, 1, 3)
        grid.setRowStretch(8, 1)  # cards of a row share its height: keep their rows on top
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
            self.setTitle(title)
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
        self.coverage.setFormat("coverage %p %" if has_fit else "coverage: after method 1")
        self.reason.setText("" if guidance.can_calibrate else guidance.reason)
        self.reason.setToolTip(guidance.reason)

    def show_state(self, text: str, state: str) -> None:
        if self._changed("state", (text, state)):
            self.readiness.set(text, state)

    def reset(self) -> None:
        self._shown.clear()
        for bar in (*self.axes, self.coverage):
            bar.setValue(0)
        self.reason.clear()
