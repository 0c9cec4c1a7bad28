"""The segment's orientation in 3D: OpenGL (pyqtgraph.opengl) when the platform has it, a
QPainter-drawn scene otherwise (the offscreen platform has no OpenGL).

Both views draw the same scene: the body segment the unit is on, shaded, in a shape of its
own (:data:`SHAPES`: tapered limbs, a pelvis block, a foot with its ankle...; long along body
z, proximal end up) with the sensor unit on its +x face and the sensor axes (x red, y green,
z blue), a ground grid and the world frame (ENU: east, north, up; the triad's N is the one
north marker). They take rotation matrices body -> world,
computed by the caller from magcal's posture estimates. ``set_bodies`` draws several
orientations overlaid: the first shaded, the others as outlines in their series colour.

``make_orientation_view(force_fallback=True)`` or the environment variable
``MAGCAL_STUDIO_NO_GL=1`` choose the painted view even where OpenGL works.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
from PySide6.QtCore import QPointF, QRectF, Qt
from PySide6.QtGui import QColor, QGuiApplication, QPainter, QPalette, QPen, QPolygonF
from PySide6.QtWidgets import QWidget

from .theme import AXIS_PENS, palette_colour

NO_GL_ENV = "MAGCAL_STUDIO_NO_GL"
UNIT_HALF = np.array([0.08, 0.22, 0.28])       # the sensor unit, on the segment's +x face
UNIT_Z = 0.35                                  # the unit's height on the segment's main block
AXIS_LENGTH = 0.75                             # sensor axes, from the unit's centre
GROUND_Z, GRID_HALF, GRID_STEP = -1.4, 2.0, 0.5
SEGMENT_COLOUR = QColor(150, 160, 172)         # a mid grey: shaded faces read on dark and light
UNIT_COLOUR = QColor(70, 78, 90)
WORLD_LABELS = ("E", "N", "up")                # the world triad: the only north marker
AXES_NOTE = "sensor axes: x red, y green, z blue; world: east, north, up"
_CORNERS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
_FACES = [(0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5)]
_EDGES = [(a, b) for a in range(8) for b in range(a + 1, 8)
          if np.sum(_CORNERS[a] != _CORNERS[b]) == 1]
_NO_GL_PLATFORMS = {"offscreen", "minimal"}
CAMERA_AZIMUTH_DEG, CAMERA_ELEVATION_DEG = -60.0, 22.0
VIEW_SPAN = 5.6  # scene units across the view's shorter side (both views)


@dataclass
class Body:
    """One orientation to draw: ``colour`` is the outline of an overlaid body."""

    name: str
    rotation: np.ndarray
    colour: str = ""


@dataclass(frozen=True)
class Block:
    """A box in the body frame whose -z end is narrowed by ``taper`` (x, y factors): a limb
    is wide at its proximal (+z) end."""

    centre: tuple[float, float, float]
    half: tuple[float, float, float]
    taper: tuple[float, float] = (1.0, 1.0)

    def corners(self) -> np.ndarray:
        """The 8 corners (body frame), in :data:`_CORNERS` order."""
        scale = np.where(_CORNERS[:, 2:] < 0, [*self.taper, 1.0], 1.0)
        return np.asarray(self.centre) + _CORNERS * scale * np.asarray(self.half)

    def surface_x(self, z: float) -> float:
        """The +x face's distance from the block's axis at body height ``z``."""
        low, high = self.centre[2] - self.half[2], self.centre[2] + self.half[2]
        along = min(1.0, max(0.0, (z - low) / (high - low)))
        return self.centre[0] + self.half[0] * (self.taper[0] + (1 - self.taper[0]) * along)


#: Each segment's shape (long along body z, proximal end up, the unit on the first block's
#: +x face); the athlete's words ("left thigh") and OpenSim's bodies map onto these names.
SHAPES: dict[str, tuple[Block, ...]] = {
    "head": (Block((0, 0, 0.1), (0.45, 0.4, 0.55), (0.75, 0.8)),
             Block((0, 0, -0.65), (0.18, 0.18, 0.2))),
    "trunk": (Block((0, 0, 0), (0.35, 0.8, 1.0), (0.85, 0.65)),
              Block((0, 0, 1.12), (0.14, 0.14, 0.12))),
    "pelvis": (Block((0, 0, 0), (0.38, 0.9, 0.42), (0.7, 0.5)),
               *(Block((0, y, -0.5), (0.2, 0.2, 0.1)) for y in (-0.55, 0.55))),
    "upper arm": (Block((0, 0, 0), (0.2, 0.2, 0.95), (0.75, 0.75)),
                  Block((0, 0, 1.05), (0.27, 0.27, 0.12))),
    "forearm": (Block((0, 0, 0.05), (0.17, 0.3, 0.95), (0.55, 0.45)),),
    "hand": (Block((0, 0, 0.25), (0.1, 0.32, 0.4), (1.0, 0.95)),
             *(Block((0, y, -0.45), (0.06, 0.065, 0.3), (0.8, 0.8))
               for y in (-0.23, -0.077, 0.077, 0.23)),
             Block((0, 0.42, 0.15), (0.06, 0.08, 0.22), (0.8, 0.8))),
    "thigh": (Block((0, 0, 0), (0.38, 0.38, 1.0), (0.55, 0.55)),
              Block((0.06, 0, -1.08), (0.2, 0.22, 0.1))),
    "shank": (Block((0, 0, 0.35), (0.28, 0.28, 0.65), (0.55, 0.55)),
              Block((0, 0, -0.65), (0.15, 0.15, 0.35), (0.85, 0.85))),
    "foot": (Block((0, 0, 0), (0.18, 0.32, 0.9), (0.45, 0.9)),
             Block((0.5, 0, 0.7), (0.32, 0.2, 0.2))),
}
#: A segment the view does not know (free text) is drawn as a plain block.
GENERIC_SHAPE = (Block((0, 0, 0), (0.25, 0.35, 1.0)),)
_SIDES = ("left ", "right ")


def shape_name(segment: str) -> str:
    """The :data:`SHAPES` key for a segment given as the athlete's words ("left thigh",
    "thigh") or an OpenSim body ("femur_l"); '' when none fits."""
    from .segment_picture import segment_and_side
    return segment_and_side(segment)[0]


def segment_shape(segment: str) -> tuple[Block, ...]:
    return SHAPES.get(shape_name(segment), GENERIC_SHAPE)


def unit_block(shape: tuple[Block, ...]) -> Block:
    """The sensor unit, on the main block's +x face."""
    main = shape[0]
    return Block((main.surface_x(UNIT_Z) + UNIT_HALF[0], main.centre[1], UNIT_Z),
                 tuple(UNIT_HALF))


def face_normals(corners: np.ndarray) -> np.ndarray:
    """Outward unit normals of the 6 faces of a (tapered) block's corners."""
    centre = corners.mean(axis=0)
    normals = []
    for face in _FACES:
        a, b, c, d = corners[list(face)]
        normal = np.cross(c - a, d - b)
        normal /= np.linalg.norm(normal)
        normals.append(normal if np.dot(normal, (a + c) / 2 - centre) > 0 else -normal)
    return np.array(normals)


def grid_lines() -> list[tuple[np.ndarray, np.ndarray]]:
    ticks = np.arange(-GRID_HALF, GRID_HALF + 1e-9, GRID_STEP)
    lines = [(np.array([t, -GRID_HALF, GROUND_Z]), np.array([t, GRID_HALF, GROUND_Z]))
             for t in ticks]
    return lines + [(np.array([-GRID_HALF, t, GROUND_Z]), np.array([GRID_HALF, t, GROUND_Z]))
                    for t in ticks]


def world_origin() -> np.ndarray:
    """The world triad sits on the ground, in the grid's south-west corner."""
    return np.array([-GRID_HALF, -GRID_HALF, GROUND_Z])


def sensor_axes(rotation: np.ndarray, shape: tuple[Block, ...] = GENERIC_SHAPE
                ) -> list[tuple[np.ndarray, np.ndarray]]:
    """(start, end) of the sensor's x, y, z axes in the world frame."""
    rotation = np.asarray(rotation)
    start = rotation @ np.asarray(unit_block(shape).centre)
    return [(start, start + AXIS_LENGTH * rotation[:, axis]) for axis in range(3)]


def shade(normal_world: np.ndarray) -> float:
    """Brightness 0.45..1 of a face: lit from above and from the camera's side."""
    return 0.45 + 0.55 * max(0.0, float(np.dot(normal_world, LIGHT)))


def camera_matrix(azimuth_deg: float = CAMERA_AZIMUTH_DEG,
                  elevation_deg: float = CAMERA_ELEVATION_DEG) -> np.ndarray:
    """World -> camera (x right, y up, z towards the viewer), orthographic."""
    yaw, elev = np.radians(azimuth_deg), np.radians(elevation_deg)
    rz = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    rx = np.array([[1, 0, 0], [0, np.cos(elev), -np.sin(elev)],
                   [0, np.sin(elev), np.cos(elev)]])
    return rx @ np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]]) @ rz


#: The camera's direction from the scene, as pyqtgraph's GL camera takes it.
_TOWARDS_CAMERA = camera_matrix().T @ np.array([0.0, 0.0, 1.0])
CAMERA_VIEW_AZIMUTH_DEG = float(np.degrees(np.arctan2(_TOWARDS_CAMERA[1], _TOWARDS_CAMERA[0])))
LIGHT = camera_matrix().T @ np.array([0.0, 0.0, 1.0]) + np.array([0.0, 0.0, 1.0])
LIGHT /= np.linalg.norm(LIGHT)


class BoxView(QWidget):
    """The scene under a fixed oblique camera, painted with QPainter."""

    def __init__(self, parent=None):
        super().__init__(parent)
        self.bodies: list[Body] = [Body("", np.eye(3))]
        self.caption = ""
        self.segment = ""
        self.shape = GENERIC_SHAPE
        self.setMinimumSize(240, 240)
        self._camera = camera_matrix()

    def set_segment(self, segment: str) -> None:
        """Draw the segment the unit is on (the athlete's words or an OpenSim body name)."""
        self.segment, self.shape = segment, segment_shape(segment)
        self.update()

    def set_rotation(self, rotation: np.ndarray) -> None:
        self.set_bodies([Body("", np.asarray(rotation))])

    def set_bodies(self, bodies: list[Body]) -> None:
        self.bodies = list(bodies)
        self.update()

    def set_caption(self, text: str) -> None:
        self.caption = text
        self.update()

    # -- painting -----------------------------------------------------------------------------
    def _screen(self, point: np.ndarray) -> QPointF:
        p = self._camera @ point
        return self._centre + QPointF(p[0] * self._scale, -p[1] * self._scale)

    def paintEvent(self, event) -> None:
        painter = QPainter(self)
        painter.setRenderHint(QPainter.RenderHint.Antialiasing)
        painter.fillRect(self.rect(), palette_colour(QPalette.ColorRole.Base))
        self._scale = min(self.width(), self.height()) / VIEW_SPAN
        self._centre = QPointF(self.width() / 2, self.height() * 0.46)
        self._paint_ground(painter)
        if self.bodies:
            self._paint_solid(painter, self.bodies[0].rotation)
        for body in self.bodies[1:]:
            self._paint_outline(painter, body)
        if self.bodies:
            self._paint_axes(painter, self.bodies[0].rotation)
        self._paint_legend(painter)
        painter.end()

    def _line(self, painter, a, b) -> None:
        painter.drawLine(self._screen(a), self._screen(b))

    def _paint_ground(self, painter: QPainter) -> None:
        grid = palette_colour(QPalette.ColorRole.Text)
        grid.setAlpha(60)
        painter.setPen(QPen(grid, 1))
        for a, b in grid_lines():
            self._line(painter, a, b)
        origin = world_origin()
        bold = painter.font()
        for axis, label in enumerate(WORLD_LABELS):
            end = origin + 0.8 * np.eye(3)[axis]
            painter.setPen(QPen(QColor(AXIS_PENS[axis]), 2))
            self._line(painter, origin, end)
            bold.setBold(label == "N")
            painter.setFont(bold)
            painter.drawText(self._screen(end + 0.12 * np.eye(3)[axis]) + QPointF(-4, 4), label)
        bold.setBold(False)
        painter.setFont(bold)

    def _paint_solid(self, painter: QPainter, rotation: np.ndarray) -> None:
        rotation = np.asarray(rotation)
        faces = []
        blocks = [(b, SEGMENT_COLOUR) for b in self.shape] + [(unit_block(self.shape),
                                                                UNIT_COLOUR)]
        for block, colour in blocks:
            corners = block.corners() @ rotation.T
            camera = corners @ self._camera.T
            for face, normal in zip(_FACES, face_normals(corners), strict=True):
                if (self._camera @ normal)[2] > 0:  # faces the camera
                    faces.append((camera[list(face), 2].mean(), corners[list(face)], colour,
                                  shade(normal)))
        outline = palette_colour(QPalette.ColorRole.Text)
        outline.setAlpha(140)
        painter.setPen(QPen(outline, 1))
        for _, corners, colour, brightness in sorted(faces, key=lambda f: f[0]):
            painter.setBrush(colour.darker(int(100 / brightness)))
            painter.drawPolygon(QPolygonF([self._screen(c) for c in corners]))

    def _paint_outline(self, painter: QPainter, body: Body) -> None:
        painter.setPen(QPen(QColor(body.colour or AXIS_PENS[2]), 2, Qt.PenStyle.DashLine))
        for a, b in outline_segments(body.rotation, self.shape):
            self._line(painter, a, b)

    def _paint_axes(self, painter: QPainter, rotation: np.ndarray) -> None:
        for axis, (a, b) in enumerate(sensor_axes(rotation, self.shape)):
            painter.setPen(QPen(QColor(AXIS_PENS[axis]), 3, Qt.PenStyle.SolidLine,
                                Qt.PenCapStyle.RoundCap))
            self._line(painter, a, b)
            painter.drawText(self._screen(b) + QPointF(3, -3), "xyz"[axis])

    def _paint_legend(self, painter: QPainter) -> None:
        text = palette_colour(QPalette.ColorRole.Text)
        for row, (line, colour) in enumerate(legend_lines(self.caption, self.bodies,
                                                          self.segment)):
            painter.setPen(QColor(colour) if colour else text)
            height = painter.fontMetrics().height()
            painter.drawText(QRectF(8, 4 + row * height, self.width() - 16, height),
                             Qt.AlignmentFlag.AlignLeft, line)
        paint_axes_note(painter, self.width(), self.height(), text)


def outline_segments(rotation: np.ndarray, shape: tuple[Block, ...]
                     ) -> list[tuple[np.ndarray, np.ndarray]]:
    """The edges (world frame) of every block of an overlaid body's shape."""
    lines = []
    for block in shape:
        corners = block.corners() @ np.asarray(rotation).T
        lines += [(corners[a], corners[b]) for a, b in _EDGES]
    return lines


def paint_axes_note(painter: QPainter, width: int, height: int, colour: QColor) -> None:
    """The colour key at the view's foot, on two lines where one does not fit."""
    painter.setPen(colour)
    lines = 1 if painter.fontMetrics().horizontalAdvance(AXES_NOTE) <= width - 16 else 2
    box = lines * painter.fontMetrics().height()
    painter.drawText(QRectF(8, height - box - 4, width - 16, box),
                     Qt.AlignmentFlag.AlignLeft | Qt.TextFlag.TextWordWrap, AXES_NOTE)


def legend_lines(caption: str, bodies: list[Body], segment: str = ""
                 ) -> list[tuple[str, str]]:
    """(text, colour) rows: the caption, the segment, the shaded body, the outlined ones."""
    lines = [(caption, "")] if caption else []
    lines += [(f"segment: {segment}", "")] if segment else []
    lines += [(f"shaded: {b.name}", "") for b in bodies[:1] if b.name]
    lines += [(f"outline: {b.name}", b.colour) for b in bodies[1:] if b.name]
    return lines


def gl_available() -> bool:
    if os.environ.get(NO_GL_ENV, "") not in ("", "0"):
        return False
    if QGuiApplication.platformName() in _NO_GL_PLATFORMS:
        return False
    try:
        import pyqtgraph.opengl  # noqa: F401
    except ImportError:
        return False
    return True


def make_orientation_view(parent=None, *, force_fallback: bool = False) -> QWidget:
    """The OpenGL view when it works here (and is not refused), the painted scene otherwise."""
    if not force_fallback and gl_available():
        from .orientation_gl import GLBoxView
        return GLBoxView(parent)
    return BoxView(parent)
