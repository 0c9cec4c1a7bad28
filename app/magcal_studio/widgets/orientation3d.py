"""The segment's orientation in 3D: OpenGL (pyqtgraph.opengl) when the platform has it, a
QPainter-drawn box otherwise (the offscreen platform has no OpenGL).

Both take rotation matrices body -> world (ENU, z up), computed by the caller from magcal's
posture estimates; the box is the segment, long along body z, the unit's face along body x.
"""

from __future__ import annotations

import numpy as np
from PySide6.QtCore import QPointF
from PySide6.QtGui import QColor, QGuiApplication, QPainter, QPalette, QPen, QPolygonF
from PySide6.QtWidgets import QWidget

from .theme import AXIS_PENS, palette_colour

HALF_SIZE = np.array([0.25, 0.35, 1.0])  # box half-extents along body x, y, z
_CORNERS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
_FACES = [(0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5)]
_FACE_AXIS = [0, 0, 1, 1, 2, 2]  # the body axis each face is normal to
_NO_GL_PLATFORMS = {"offscreen", "minimal"}


class BoxView(QWidget):
    """A shaded box under a fixed oblique camera, painted with QPainter."""

    def __init__(self, parent=None):
        super().__init__(parent)
        self.rotation = np.eye(3)
        self.setMinimumSize(240, 240)
        yaw, elev = np.radians(-60), np.radians(20)  # camera: world -> (right, up, out)
        rz = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
        rx = np.array([[1, 0, 0], [0, np.cos(elev), -np.sin(elev)],
                       [0, np.sin(elev), np.cos(elev)]])
        self._camera = rx @ np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]]) @ rz

    def set_rotation(self, rotation: np.ndarray) -> None:
        self.rotation = np.asarray(rotation)
        self.update()

    def paintEvent(self, event) -> None:
        painter = QPainter(self)
        painter.setRenderHint(QPainter.RenderHint.Antialiasing)
        scale = min(self.width(), self.height()) / 2.8
        centre = QPointF(self.width() / 2, self.height() / 2)
        view = self._camera @ self.rotation           # body -> camera (x right, y up, z out)
        points = (_CORNERS * HALF_SIZE) @ view.T
        to_screen = lambda p: centre + QPointF(p[0] * scale, -p[1] * scale)  # noqa: E731
        normals = view.T  # rows: body axes in camera frame
        order = sorted(range(6), key=lambda f: points[list(_FACES[f]), 2].mean())
        outline = palette_colour(QPalette.ColorRole.Text)
        for f in order:
            axis, sign = _FACE_AXIS[f], (-1 if f % 2 == 0 else 1)
            facing = sign * normals[axis][2]
            if facing <= 0:
                continue
            colour = QColor(AXIS_PENS[axis])
            colour.setAlphaF(0.35 + 0.6 * facing)
            painter.setBrush(colour)
            painter.setPen(QPen(outline, 1))
            painter.drawPolygon(QPolygonF([to_screen(points[i]) for i in _FACES[f]]))
        painter.setPen(outline)
        painter.drawText(8, 16, "x red, y green, z blue (segment axis)")
        painter.end()


def gl_available() -> bool:
    if QGuiApplication.platformName() in _NO_GL_PLATFORMS:
        return False
    try:
        import pyqtgraph.opengl  # noqa: F401
    except ImportError:
        return False
    return True


def make_orientation_view(parent=None) -> QWidget:
    """The OpenGL view when it works here, the QPainter box otherwise."""
    if gl_available():
        from .orientation_gl import GLBoxView
        return GLBoxView(parent)
    return BoxView(parent)
