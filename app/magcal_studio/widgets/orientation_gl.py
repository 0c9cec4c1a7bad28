"""The OpenGL variant of the orientation view (imported only where OpenGL works): the same
scene as the painted :class:`~.orientation3d.BoxView`, in the palette's colours."""

from __future__ import annotations

import numpy as np
import pyqtgraph.opengl as gl
from PySide6.QtCore import QRectF, Qt
from PySide6.QtGui import QColor, QFont, QMatrix4x4, QPainter, QPalette, QVector3D
from PySide6.QtWidgets import QApplication

from . import orientation3d as scene
from .theme import palette_colour

MAX_OUTLINES = 8
# Two triangles per box face, as indices into scene._CORNERS.
_TRIANGLES = np.array([[a, b, c] for (a, b, c, d) in scene._FACES for a, b, c in
                       ((a, b, c), (a, c, d))])


def _rgba(colour: QColor, alpha: float = 1.0) -> tuple[float, float, float, float]:
    return (colour.redF(), colour.greenF(), colour.blueF(), alpha)


# _TRIANGLES come in pairs, one pair per face of scene._FACES
_TRIANGLE_NORMALS = np.repeat(scene._FACE_NORMALS, 2, axis=0)


class _ShadedBox:
    """A box mesh whose face colours are lit on the CPU with the painted view's light, so
    that both views scene.shade alike (and no shader convention decides which side is lit)."""

    def __init__(self, centre: np.ndarray, half: np.ndarray, colour: QColor):
        self.colour = np.array(_rgba(colour))
        self.vertexes = centre + scene._CORNERS * half
        self.item = gl.GLMeshItem(meshdata=self._mesh(np.eye(3)), smooth=False,
                                  drawEdges=True, edgeColor=(0.1, 0.1, 0.1, 0.7),
                                  glOptions="opaque")

    def _mesh(self, rotation: np.ndarray) -> gl.MeshData:
        brightness = [scene.shade(rotation @ n) for n in _TRIANGLE_NORMALS]
        colours = np.array([[*(self.colour[:3] * b), 1.0] for b in brightness])
        return gl.MeshData(vertexes=self.vertexes, faces=_TRIANGLES, faceColors=colours)

    def relight(self, rotation: np.ndarray) -> None:
        self.item.setMeshData(meshdata=self._mesh(np.asarray(rotation)))


class GLBoxView(gl.GLViewWidget):
    def __init__(self, parent=None):
        super().__init__(parent)
        self.setMinimumSize(240, 240)
        self.bodies: list[scene.Body] = []
        self.setCameraPosition(pos=QVector3D(0.0, 0.0, -0.4), distance=7.0,
                               elevation=scene.CAMERA_ELEVATION_DEG,
                               azimuth=scene.CAMERA_VIEW_AZIMUTH_DEG)
        self._build_ground()
        self.boxes = [_ShadedBox(np.zeros(3), scene.HALF_SIZE, scene.SEGMENT_COLOUR),
                      _ShadedBox(scene.UNIT_CENTRE, scene.UNIT_HALF, scene.UNIT_COLOUR)]
        axes = np.vstack([[scene.UNIT_CENTRE, scene.UNIT_CENTRE + scene.AXIS_LENGTH * np.eye(3)[a]]
                          for a in range(3)])
        colours = np.repeat([_rgba(QColor(c)) for c in scene.AXIS_PENS], 2, axis=0)
        self.axes = gl.GLLinePlotItem(pos=axes, color=colours, width=3, mode="lines",
                                      antialias=True, glOptions="opaque")
        label_at = scene.UNIT_CENTRE + 1.1 * scene.AXIS_LENGTH * np.eye(3)
        self.axis_labels = [gl.GLTextItem(pos=label_at[a],
                                          text="xyz"[a], color=QColor(scene.AXIS_PENS[a]),
                                          font=QApplication.font())
                            for a in range(3)]
        self.outlines = [gl.GLLinePlotItem(mode="lines", width=2, antialias=True)
                         for _ in range(MAX_OUTLINES)]
        for item in (*[b.item for b in self.boxes], self.axes, *self.axis_labels,
                     *self.outlines):
            self.addItem(item)
        self.caption = ""
        self.apply_palette()
        self.set_rotation(np.eye(3))

    def _build_ground(self) -> None:
        self.grid = gl.GLGridItem()
        self.grid.setSize(2 * scene.GRID_HALF, 2 * scene.GRID_HALF)
        self.grid.setSpacing(scene.GRID_STEP, scene.GRID_STEP)
        self.grid.translate(0, 0, scene.GROUND_Z)
        origin = scene.world_origin()
        triad = np.vstack([[origin, origin + 0.8 * np.eye(3)[a]] for a in range(3)])
        self.world = gl.GLLinePlotItem(
            pos=triad, color=np.repeat([_rgba(QColor(c)) for c in scene.AXIS_PENS], 2, axis=0),
            width=2, mode="lines", antialias=True)
        half, ground = scene.GRID_HALF, scene.GROUND_Z
        north = np.array([[0, half - 0.8, ground], [0, half, ground]])
        self.north = gl.GLLinePlotItem(pos=north, color=_rgba(QColor(scene.AXIS_PENS[1])), width=4,
                                       mode="lines", antialias=True)
        bold = QFont(QApplication.font())
        bold.setBold(True)
        self.world_labels = [gl.GLTextItem(pos=origin + 0.95 * np.eye(3)[a], text=label,
                                           color=QColor(scene.AXIS_PENS[a]),
                                           font=QApplication.font())
                             for a, label in enumerate(scene.WORLD_LABELS)]
        self.world_labels.append(gl.GLTextItem(pos=(0, half + 0.3, ground), text="N",
                                               color=QColor(scene.AXIS_PENS[1]), font=bold))
        for item in (self.grid, self.world, self.north, *self.world_labels):
            self.addItem(item)

    def apply_palette(self) -> None:
        """Background and grid from the palette: readable on dark and light themes."""
        self.setBackgroundColor(palette_colour(QPalette.ColorRole.Base))
        grid = palette_colour(QPalette.ColorRole.Text)
        grid.setAlpha(70)
        self.grid.setColor(grid)

    def set_rotation(self, rotation: np.ndarray) -> None:
        self.set_bodies([scene.Body("", np.asarray(rotation))])

    def set_caption(self, text: str) -> None:
        self.caption = text
        self.update()

    def set_bodies(self, bodies: list[scene.Body]) -> None:
        self.bodies = list(bodies)
        if bodies:
            self._place_solid(bodies[0].rotation)
        spare = [None] * (MAX_OUTLINES - len(bodies[1:MAX_OUTLINES + 1]))
        for item, body in zip(self.outlines, [*bodies[1:MAX_OUTLINES + 1], *spare], strict=True):
            item.setVisible(body is not None)
            if body is not None:
                corners = (scene._CORNERS * scene.HALF_SIZE) @ np.asarray(body.rotation).T
                item.setData(pos=corners[np.array(scene._EDGES).ravel()],
                             color=_rgba(QColor(body.colour or scene.AXIS_PENS[2])))
        self.update()

    def _place_solid(self, rotation: np.ndarray) -> None:
        matrix = np.eye(4)
        matrix[:3, :3] = rotation
        transform = QMatrix4x4(*matrix.flatten())
        for box in self.boxes:
            box.relight(rotation)
        for item in (*[b.item for b in self.boxes], self.axes, *self.axis_labels):
            item.setTransform(transform)

    def paintGL(self, *args, **kwds) -> None:
        super().paintGL(*args, **kwds)
        self._paint_overlay()

    def _paint_overlay(self) -> None:
        """The legend, drawn with QPainter over the GL scene (as the painted view does)."""
        painter = QPainter(self)
        text = palette_colour(QPalette.ColorRole.Text)
        height = painter.fontMetrics().height()
        for row, (line, colour) in enumerate(scene.legend_lines(self.caption, self.bodies)):
            painter.setPen(QColor(colour) if colour else text)
            painter.drawText(QRectF(8, 4 + row * height, self.width() - 16, height),
                             Qt.AlignmentFlag.AlignLeft, line)
        painter.setPen(text)
        painter.drawText(QRectF(8, self.height() - height - 4, self.width() - 16, height),
                         Qt.AlignmentFlag.AlignLeft, scene.AXES_NOTE)
        painter.end()
