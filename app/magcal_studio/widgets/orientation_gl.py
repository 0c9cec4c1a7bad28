"""The OpenGL variant of the orientation view (imported only where OpenGL works)."""

from __future__ import annotations

import numpy as np
import pyqtgraph.opengl as gl
from PySide6.QtGui import QMatrix4x4

from .orientation3d import HALF_SIZE


class GLBoxView(gl.GLViewWidget):
    def __init__(self, parent=None):
        super().__init__(parent)
        self.setMinimumSize(240, 240)
        self.setCameraPosition(distance=4, elevation=20, azimuth=-60)
        self.addItem(gl.GLGridItem())
        self.box = gl.GLBoxItem()
        self.box.setSize(*(2 * HALF_SIZE))
        self.axes = gl.GLAxisItem()
        self.axes.setSize(*(1.5 * HALF_SIZE))
        for item in (self.box, self.axes):
            self.addItem(item)
        self.set_rotation(np.eye(3))

    def set_rotation(self, rotation: np.ndarray) -> None:
        matrix = np.eye(4)
        matrix[:3, :3] = rotation
        box = matrix.copy()
        box[:3, 3] = -np.asarray(rotation) @ HALF_SIZE  # GLBoxItem spans 0..size: centre it
        self.box.setTransform(QMatrix4x4(*box.flatten()))
        self.axes.setTransform(QMatrix4x4(*matrix.flatten()))
