"""A pictogram of the athlete (front view) with the chosen segment highlighted, and the
segment field every page uses.

Segments are offered by the names OpenSim's models know (:data:`magcal.segments.OPENSIM_BODIES`,
"femur_r \u2014 right thigh"): what the app writes into a recording's ``# segment:`` line is
that name, so that ``magcal posture --format opensense`` places the column on the model body.
The guidance (what motion to ask for) speaks of the athlete's segment and side ("thigh",
"right"): :func:`segment_and_side` goes from any name to those by
:func:`magcal.segments.column_label`'s one rule.

Drawn with QPainter in palette colours, so it needs no image files and follows dark/light
themes. The athlete's left is on the viewer's right.
"""

from __future__ import annotations

from PySide6.QtCore import QPointF, QRectF, QSize, Qt
from PySide6.QtGui import QPainter, QPalette, QPen
from PySide6.QtWidgets import QComboBox, QWidget

from magcal.errors import InputError
from magcal.guidance import SEGMENTS, SIDED_SEGMENTS
from magcal.segments import OPENSIM_BODIES, column_label

from .theme import palette_colour

SIDES = ("left", "right")
#: The head has no body of its own in OpenSim's gait models (the torso carries it).
HEAD_CHOICE = ("head", "no OpenSim body")


def athlete_words(segment: str, side: str = "") -> str:
    """``left thigh``; axial segments have no side."""
    return f"{side} {segment}" if side and segment in SIDED_SEGMENTS else segment


def _label(text: str) -> str:
    try:
        return column_label(text)
    except InputError:
        return ""


#: The OpenSense label of each (segment, side) the guidance knows.
_BY_LABEL = {_label(athlete_words(segment, side)): (segment, side if segment in
                                                     SIDED_SEGMENTS else "")
             for segment in SEGMENTS for side in SIDES}


def segment_and_side(text: str) -> tuple[str, str]:
    """("thigh", "left") from "femur_l", "left thigh", "LeftThigh"; ("", "") when the text
    names no segment the guidance knows (a free-text name)."""
    return _BY_LABEL.get(_label(text), ("", ""))


def body_name(segment: str, side: str = "") -> str:
    """The name written into recordings: OpenSim's body ("femur_l"), or the label of
    :func:`magcal.segments.column_label` for a segment OpenSim has no body for ("head")."""
    return _label(athlete_words(segment, side))


def segment_choices() -> list[tuple[str, str]]:
    """(name, text shown) for every segment field: OpenSim's bodies with the operator's
    words beside them, then the head."""
    bodies = [(b.name, b.words) for b in OPENSIM_BODIES] + [HEAD_CHOICE]
    return [(name, name if words == name else f"{name} \u2014 {words}")
            for name, words in bodies]


def segment_text(segment: str, side: str = "") -> str:
    """"femur_l (left thigh)": the written name and the operator's words, for titles."""
    name, words = body_name(segment, side), athlete_words(segment, side)
    return name if name == words else f"{name} ({words})"


def named_segment(text: str) -> str:
    """:func:`segment_text` of a segment given by any of its names ("left thigh", "femur_l");
    a free-text name as it is."""
    segment, side = segment_and_side(text)
    return segment_text(segment, side) if segment else text


class SegmentField(QComboBox):
    """A segment chosen by its OpenSim body name; :meth:`segment_and_side` for the guidance."""

    def __init__(self, parent=None):
        super().__init__(parent)
        for name, text in segment_choices():
            self.addItem(text, name)
        self.setSizeAdjustPolicy(QComboBox.SizeAdjustPolicy.AdjustToMinimumContentsLengthWithIcon)
        self.setMinimumContentsLength(len("humerus_r \u2014 right upper"))  # the list is wider
        hint = ("The body segment by the name OpenSim's models give it (written into the "
                "recording, so that OpenSense places the sensor on that body)")
        # the whole name first: a table cell elides it
        self.currentTextChanged.connect(lambda name: self.setToolTip(f"{name}\n{hint}"))
        self.setToolTip(f"{self.currentText()}\n{hint}")

    def set_segment(self, segment: str, side: str = "") -> None:
        index = self.findData(body_name(segment, side))
        if index >= 0:
            self.setCurrentIndex(index)

    def body(self) -> str:
        return self.currentData() or ""

    def segment_and_side(self) -> tuple[str, str]:
        return segment_and_side(self.body())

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
