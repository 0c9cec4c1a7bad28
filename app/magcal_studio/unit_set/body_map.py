"""The body map of a set: every segment with a unit on it drawn in its state's colour and
labelled with the unit's id; clicking a segment assigns it (:attr:`BodyMap.segment_clicked`).
Segments are named as OpenSim's models name them, with the operator's words beside them
("femur_l \u2014 left thigh"): under the pointer (tooltip) and for the selected unit's segment.

Reuses the athlete pictogram of :class:`magcal_studio.widgets.segment_picture.SegmentPicture`
(same bones, same palette colours), so it follows dark and light themes.
"""

from __future__ import annotations

import math

from PySide6.QtCore import QPointF, QRect, QRectF, Qt, Signal
from PySide6.QtGui import QFontMetrics, QPainter, QPalette, QPen

from ..widgets.segment_picture import (
    HEAD_CENTRE,
    HEAD_RADIUS,
    SegmentPicture,
    athlete_words,
    body_name,
)
from ..widgets.theme import palette_colour, state_colour

CAPTION_FLAGS = Qt.AlignmentFlag.AlignCenter | Qt.TextFlag.TextWordWrap
CLICK_HINT = "Click a segment to strap the selected unit to it"
SCALE = 0.75  # the pictogram's height to width ratio (as SegmentPicture draws it)
MIN_LABEL_SCALE = 0.6  # the smallest label font, as a fraction of the widget's


class BodyMap(SegmentPicture):
    segment_clicked = Signal(str, str)  # segment, side ('' for axial segments)

    def __init__(self, parent=None):
        super().__init__(parent)
        self.marks: dict[tuple[str, str], tuple[str, str]] = {}  # (segment, side) -> id, state
        self.current: tuple[str, str] | None = None  # the selected unit's segment
        self.setMinimumSize(220, 300)
        self.setMouseTracking(True)  # the tooltip names the segment under the pointer
        self.setToolTip(CLICK_HINT)

    def set_marks(self, marks: dict[tuple[str, str], tuple[str, str]],
                  current: tuple[str, str] | None = None) -> None:
        """``marks``: (segment, side) -> (unit ids, state: pass, warn, fail or idle)."""
        self.marks, self.current = dict(marks), current
        self.update()

    # -- geometry -----------------------------------------------------------------------------
    def _caption(self) -> str:
        lines = ["athlete seen from the front"]
        return "\n".join(lines + [segment_name(*self.current)] if self.current else lines)

    def _footer(self) -> int:
        """Room under the athlete for the caption, wrapped to the map's width."""
        box = self.fontMetrics().boundingRect(QRect(0, 0, self.width(), 1000), CAPTION_FLAGS,
                                              self._caption())
        return box.height() + 4

    def _frame(self) -> tuple[float, QPointF]:
        room = self.height() - self._footer()
        size = min(self.width(), room * SCALE)
        origin = QPointF(self.width() / 2, (room - size / SCALE) / 2)
        return size, origin

    def _point(self, xy) -> QPointF:
        size, origin = self._frame()
        return origin + QPointF(xy[0] * size / SCALE, xy[1] * size / SCALE)

    def _segments(self):
        """(segment, side, start, end) per bone, the head as a zero-length bone."""
        for name, side, a, b in self._bones():
            if name != "shoulders":
                yield name, side, self._point(a), self._point(b)
        head = self._point(HEAD_CENTRE)
        yield "head", "", head, head

    def segment_at(self, point: QPointF) -> tuple[str, str] | None:
        """The segment nearest to ``point`` (within a few pixels of its line)."""
        size, _ = self._frame()
        best, best_distance = None, 0.08 * size / SCALE
        for name, side, a, b in self._segments():
            distance = _distance_to_segment(point, a, b)
            if name == "head":
                distance = max(0.0, distance - HEAD_RADIUS * size / SCALE)
            if distance < best_distance:
                best, best_distance = (name, side), distance
        return best

    def mouseMoveEvent(self, event) -> None:
        hit = self.segment_at(event.position())
        self.setToolTip(f"{segment_name(*hit)}: click to strap the selected unit to it"
                        if hit else CLICK_HINT)

    def mousePressEvent(self, event) -> None:
        hit = self.segment_at(event.position())
        if hit:
            self.segment_clicked.emit(*hit)

    # -- painting -----------------------------------------------------------------------------
    def paintEvent(self, event) -> None:
        painter = QPainter(self)
        painter.setRenderHint(QPainter.RenderHint.Antialiasing)
        size, _ = self._frame()
        body = palette_colour(QPalette.ColorRole.Text)  # as SegmentPicture: Mid is near-black
        body.setAlpha(110)                               # on dark palettes
        text = palette_colour(QPalette.ColorRole.Text)
        accent = palette_colour(QPalette.ColorRole.Highlight)
        labels = []
        for name, side, a, b in self._segments():
            mark = self.marks.get((name, side))
            colour = body if mark is None else (state_colour(mark[1]) if mark[1] != "idle"
                                                else accent)
            width = size * (0.05 if mark else 0.025)
            if (name, side) == self.current:
                painter.setPen(QPen(text, width + 4, Qt.PenStyle.SolidLine,
                                    Qt.PenCapStyle.RoundCap))
                self._draw(painter, name, a, b, size)
            painter.setPen(QPen(colour, width, Qt.PenStyle.SolidLine, Qt.PenCapStyle.RoundCap))
            self._draw(painter, name, a, b, size)
            if mark:
                reach = QPointF(HEAD_RADIUS * size / SCALE if name == "head" else 0.0, 0.0)
                labels.append((mark[0], side, a - reach, b + reach))
        painter.setPen(text)
        metrics = QFontMetrics(painter.font())
        for label, side, a, b in labels:
            self._label(painter, metrics, label, side, a, b)
        footer = self._footer()
        painter.drawText(QRectF(0, self.height() - footer, self.width(), footer),
                         CAPTION_FLAGS, self._caption())
        painter.end()

    def _draw(self, painter: QPainter, name: str, a: QPointF, b: QPointF, size: float) -> None:
        if name == "head":
            radius = HEAD_RADIUS * size / SCALE
            painter.drawEllipse(a, radius, radius)
        else:
            painter.drawLine(a, b)

    def _label(self, painter, metrics, label: str, side: str, a: QPointF, b: QPointF) -> None:
        """Unit ids beside their segment, outwards (the athlete's left is the viewer's right;
        axial segments: right of their end), in a smaller font where the room beside the
        athlete is narrower than the id (a narrow map), so that labels do not overlap."""
        centre = (a + b) / 2
        room = (min(a.x(), b.x()) - 12 if side == "right" else
                self.width() - max(a.x(), b.x()) - 12)
        font = painter.font()
        needed = metrics.horizontalAdvance(label) + 6
        if needed > room > 0:
            font.setPointSizeF(font.pointSizeF() * max(MIN_LABEL_SCALE, room / needed))
        painter.save()
        painter.setFont(font)
        small = QFontMetrics(font)
        width = small.horizontalAdvance(label) + 6
        x = min(a.x(), b.x()) - 10 - width if side == "right" else max(a.x(), b.x()) + 10
        x = min(max(2.0, x), self.width() - width - 2)
        rect = QRectF(x, centre.y() - small.height() / 2, width, small.height())
        painter.fillRect(rect, palette_colour(QPalette.ColorRole.Base))
        painter.drawText(rect, Qt.AlignmentFlag.AlignCenter, label)
        painter.restore()


def segment_name(segment: str, side: str) -> str:
    """"femur_l \u2014 left thigh"; the head has no OpenSim body: just "head"."""
    name, words = body_name(segment, side), athlete_words(segment, side)
    return name if name == words else f"{name} \u2014 {words}"


def _distance_to_segment(p: QPointF, a: QPointF, b: QPointF) -> float:
    ab, ap = b - a, p - a
    length2 = ab.x() ** 2 + ab.y() ** 2
    t = 0.0 if length2 == 0 else max(0.0, min(1.0, (ap.x() * ab.x() + ap.y() * ab.y())
                                               / length2))
    closest = a + ab * t
    return math.hypot(p.x() - closest.x(), p.y() - closest.y())
