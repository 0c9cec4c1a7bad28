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
FOV_DEG = 60.0  # pyqtgraph's default field of view, across the view's width


def camera_distance(width: int, height: int) -> float:
    """The distance at which the view's shorter side spans :data:`scene.VIEW_SPAN`, as the
    painted view's (pyqtgraph's field of view is horizontal: a wide view needs more)."""
    across = scene.VIEW_SPAN * max(1.0, width / max(1, height))
    return across / 2 / np.tan(np.radians(FOV_DEG / 2))

# Two triangles per box face, as indices into scene._CORNERS.
_TRIANGLES = np.array([[a, b, c] for (a, b, c, d) in scene._FACES for a, b, c in
                       ((a, b, c), (a, c, d))])


def _rgba(colour: QColor, alpha: float = 1.0) -> tuple[float, float, float, float]:
    return (colour.redF(), colour.greenF(), colour.blueF(), alpha)


class _ShadedBlock:
    """A block mesh whose face colours are lit on the CPU with the painted view's light, so
    that both views scene.shade alike (and no shader convention decides which side is lit)."""

    def __init__(self, block: scene.Block, colour: QColor):
        self.colour = np.array(_rgba(colour))
        self.vertexes = block.corners()
        self.normals = scene.face_normals(self.vertexes)
        self.item = gl.GLMeshItem(meshdata=self._mesh(np.eye(3)), smooth=False,
                                  drawEdges=True, edgeColor=(0.1, 0.1, 0.1, 0.7),
                                  glOptions="opaque")

    def _mesh(self, rotation: np.ndarray) -> gl.MeshData:
        brightness = np.repeat([scene.shade(rotation @ n) for n in self.normals], 2)
        colours = np.array([[*(self.colour[:3] * b), 1.0] for b in brightness])
        return gl.MeshData(vertexes=self.vertexes, faces=_TRIANGLES, faceColors=colours)

    def relight(self, rotation: np.ndarray) -> None:
        self.item.setMeshData(meshdata=self._mesh(np.asarray(rotation)))


class GLBoxView(gl.GLViewWidget):
    def __init__(self, parent=None):
        super().__init__(parent)
        self.setMinimumSize(240, 240)
        self.bodies: list[scene.Body] = []
        self.segment = ""
        self.shape = scene.GENERIC_SHAPE
        self.setCameraPosition(pos=QVector3D(0.0, 0.0, -0.4), distance=camera_distance(1, 1),
                               elevation=scene.CAMERA_ELEVATION_DEG,
                               azimuth=scene.CAMERA_VIEW_AZIMUTH_DEG)
        self._build_ground()
        self.blocks: list[_ShadedBlock] = []
        colours = np.repeat([_rgba(QColor(c)) for c in scene.AXIS_PENS], 2, axis=0)
        self.axes = gl.GLLinePlotItem(color=colours, width=3, mode="lines", antialias=True,
                                      glOptions="opaque")
        self.axis_labels = [gl.GLTextItem(text="xyz"[a], color=QColor(scene.AXIS_PENS[a]),
                                          font=QApplication.font()) for a in range(3)]
        self.outlines = [gl.GLLinePlotItem(mode="lines", width=2, antialias=True)
                         for _ in range(MAX_OUTLINES)]
        for item in (self.axes, *self.axis_labels, *self.outlines):
            self.addItem(item)
        self.caption = ""
        self.apply_palette()
        self.set_segment("")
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
        bold = QFont(QApplication.font())
        bold.setBold(True)
        self.world_labels = [gl.GLTextItem(pos=origin + 0.95 * np.eye(3)[a], text=label,
                                           color=QColor(scene.AXIS_PENS[a]),
                                           font=bold if label == "N" else QApplication.font())
                             for a, label in enumerate(scene.WORLD_LABELS)]
        for item in (self.grid, self.world, *self.world_labels):
            self.addItem(item)

    def set_segment(self, segment: str) -> None:
        """Draw the segment the unit is on (the athlete's words or an OpenSim body name)."""
        for block in self.blocks:
            self.removeItem(block.item)
        self.segment, self.shape = segment, scene.segment_shape(segment)
        self.blocks = [_ShadedBlock(b, scene.SEGMENT_COLOUR) for b in self.shape]
        self.blocks.append(_ShadedBlock(scene.unit_block(self.shape), scene.UNIT_COLOUR))
        for block in self.blocks:
            self.addItem(block.item)
        start = np.asarray(scene.unit_block(self.shape).centre)
        self.axes.setData(pos=np.vstack([[start, start + scene.AXIS_LENGTH * np.eye(3)[a]]
                                         for a in range(3)]))
        for axis, label in enumerate(self.axis_labels):
            label.setData(pos=start + 1.1 * scene.AXIS_LENGTH * np.eye(3)[axis])
        self.set_bodies(self.bodies)

    def resizeEvent(self, event) -> None:
        self.setCameraPosition(distance=camera_distance(self.width(), self.height()))
        super().resizeEvent(event)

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
                edges = scene.outline_segments(body.rotation, self.shape)
                item.setData(pos=np.array([point for edge in edges for point in edge]),
                             color=_rgba(QColor(body.colour or scene.AXIS_PENS[2])))
        self.update()

    def _place_solid(self, rotation: np.ndarray) -> None:
        matrix = np.eye(4)
        matrix[:3, :3] = rotation
        transform = QMatrix4x4(*matrix.flatten())
        for block in self.blocks:
            block.relight(rotation)
        for item in (*[b.item for b in self.blocks], self.axes, *self.axis_labels):
            item.setTransform(transform)

    def paintGL(self, *args, **kwds) -> None:
        super().paintGL(*args, **kwds)
        self._paint_overlay()

    def _paint_overlay(self) -> None:
        """The legend, drawn with QPainter over the GL scene (as the painted view does)."""
        painter = QPainter(self)
        text = palette_colour(QPalette.ColorRole.Text)
        height = painter.fontMetrics().height()
        for row, (line, colour) in enumerate(scene.legend_lines(self.caption, self.bodies,
                                                                self.segment)):
            painter.setPen(QColor(colour) if colour else text)
            painter.drawText(QRectF(8, 4 + row * height, self.width() - 16, height),
                             Qt.AlignmentFlag.AlignLeft, line)
        scene.paint_axes_note(painter, self.width(), self.height(), text)
        painter.end()
