"""MotionCal-style coverage of field directions: the 100 sphere regions, upper and lower
hemisphere side by side (azimuthal equal-area projection), filled once a direction hit them."""

from __future__ import annotations

import numpy as np
from PySide6.QtCore import QPointF, QRectF, Qt
from PySide6.QtGui import QPainter, QPalette, QPen
from PySide6.QtWidgets import QSizePolicy, QWidget

from magcal.geometry import fibonacci_sphere
from magcal.guidance import N_REGIONS

from .theme import palette_colour, state_colour

_CENTRES = fibonacci_sphere(N_REGIONS)


def _projected(centres: np.ndarray) -> np.ndarray:
    """Lambert azimuthal equal-area coordinates in the unit disc, per hemisphere."""
    z = np.abs(centres[:, 2])
    r = np.sqrt(np.clip(1 - z, 0, 1))  # = sqrt(2(1-z))/sqrt(2): the rim at r = 1
    azimuth = np.arctan2(centres[:, 1], centres[:, 0])
    return np.column_stack([r * np.cos(azimuth), r * np.sin(azimuth)])


class CoverageView(QWidget):
    def __init__(self, parent=None):
        super().__init__(parent)
        self.counts = np.zeros(N_REGIONS, dtype=int)
        self._xy = _projected(_CENTRES)
        self._upper = _CENTRES[:, 2] >= 0
        self.setMinimumSize(260, 140)
        self.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Preferred)

    def set_counts(self, counts: np.ndarray) -> None:
        self.counts = np.asarray(counts)
        self.update()

    @property
    def covered_percent(self) -> float:
        return float(100 * np.mean(self.counts > 0))

    def paintEvent(self, event) -> None:
        painter = QPainter(self)
        painter.setRenderHint(QPainter.RenderHint.Antialiasing)
        text = palette_colour(QPalette.ColorRole.Text)
        hit = state_colour("ok")
        radius = min(self.width() / 4.4, self.height() / 2.4)
        dot = radius * 0.11
        for column, upper in enumerate((True, False)):
            centre = QPointF(self.width() * (0.25 + 0.5 * column), self.height() / 2 + 6)
            painter.setPen(QPen(text, 1))
            painter.setBrush(Qt.BrushStyle.NoBrush)
            painter.drawEllipse(centre, radius, radius)
            label = "upper hemisphere" if upper else "lower hemisphere"
            if painter.fontMetrics().horizontalAdvance(label) > self.width() / 2 - 4:
                label = label.split()[0]  # "upper": a small view (a set window's card)
            top = max(0.0, centre.y() - radius - 16)  # the label just above its disc
            painter.drawText(QRectF(centre.x() - self.width() / 4, top, self.width() / 2, 14),
                             Qt.AlignmentFlag.AlignCenter, label)
            for i in np.flatnonzero(self._upper == upper):
                point = centre + QPointF(*(self._xy[i] * radius))
                painter.setBrush(hit if self.counts[i] else Qt.BrushStyle.NoBrush)
                painter.setPen(QPen(hit if self.counts[i] else text, 1))
                painter.drawEllipse(point, dot, dot)
        painter.end()
