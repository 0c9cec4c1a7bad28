"""A pictogram of the athlete (front view) with the chosen segment highlighted.

Drawn with QPainter in palette colours, so it needs no image files and follows dark/light
themes. The athlete's left is on the viewer's right.
"""

from __future__ import annotations

from PySide6.QtCore import QPointF, QRectF, QSize, Qt
from PySide6.QtGui import QPainter, QPalette, QPen
from PySide6.QtWidgets import QWidget

from .theme import palette_colour

# Limb joints for the athlete's left side, x as offset from the midline (unit box 0..1).
_JOINTS = {"shoulder": (0.10, 0.20), "elbow": (0.16, 0.35), "wrist": (0.20, 0.48),
           "fingers": (0.21, 0.55), "hip": (0.06, 0.48), "knee": (0.08, 0.70),
           "ankle": (0.08, 0.90), "toes": (0.13, 0.93)}
_LIMBS = {"upper arm": ("shoulder", "elbow"), "forearm": ("elbow", "wrist"),
          "hand": ("wrist", "fingers"), "thigh": ("hip", "knee"), "shank": ("knee", "ankle"),
          "foot": ("ankle", "toes")}
_AXIAL = {"trunk": ((0.0, 0.17), (0.0, 0.46)), "pelvis": ((-0.07, 0.48), (0.07, 0.48))}
HEAD_CENTRE, HEAD_RADIUS = (0.0, 0.10), 0.06


class SegmentPicture(QWidget):
    def __init__(self, parent=None):
        super().__init__(parent)
        self.segment, self.side = "forearm", "left"

    def set_segment(self, segment: str, side: str = "") -> None:
        self.segment, self.side = segment, side
        self.updateGeometry()  # the caption's width is part of the size it needs
        self.update()

    def caption(self) -> str:
        label = f"{self.side} {self.segment}" if self.side else self.segment
        return f"sensor on the {label}"

    def minimumSizeHint(self) -> QSize:
        """At least as wide as the caption (at 1024 px it was cut at both ends)."""
        return QSize(max(160, self.fontMetrics().horizontalAdvance(self.caption()) + 8), 260)

    def _bones(self):
        """(name, side, start, end) for every drawn line, x offsets from the midline."""
        for name, (a, b) in _AXIAL.items():
            yield name, "", a, b
        yield "shoulders", "", (-0.10, 0.20), (0.10, 0.20)
        for side, sign in (("left", 1), ("right", -1)):
            for name, (a, b) in _LIMBS.items():
                (xa, ya), (xb, yb) = _JOINTS[a], _JOINTS[b]
                yield name, side, (sign * xa, ya), (sign * xb, yb)

    def paintEvent(self, event) -> None:
        painter = QPainter(self)
        painter.setRenderHint(QPainter.RenderHint.Antialiasing)
        size = min(self.width(), self.height() * 0.75)
        origin = QPointF(self.width() / 2, (self.height() - size / 0.75) / 2)
        point = lambda xy: origin + QPointF(xy[0] * size / 0.75, xy[1] * size / 0.75)  # noqa
        body = palette_colour(QPalette.ColorRole.Text)  # Mid is near-black on dark palettes
        body.setAlpha(110)
        accent = palette_colour(QPalette.ColorRole.Highlight)
        chosen = lambda name, side: name == self.segment and side in ("", self.side)  # noqa
        for name, side, a, b in self._bones():
            on = chosen(name, side)
            width = size * (0.05 if on else 0.025)
            painter.setPen(QPen(accent if on else body, width, Qt.PenStyle.SolidLine,
                                Qt.PenCapStyle.RoundCap))
            painter.drawLine(point(a), point(b))
        on = self.segment == "head"
        painter.setPen(QPen(accent if on else body, size * (0.03 if on else 0.02)))
        painter.setBrush(accent if on else Qt.BrushStyle.NoBrush)
        radius = HEAD_RADIUS * size / 0.75
        painter.drawEllipse(point(HEAD_CENTRE), radius, radius)
        painter.setPen(palette_colour(QPalette.ColorRole.Text))
        painter.drawText(QRectF(0, self.height() - 20, self.width(), 20),
                         Qt.AlignmentFlag.AlignCenter, self.caption())
        painter.end()
