"""The paper's Figs. 3-5 for a validation report: roll, pitch and yaw over time.

Reference, gyro integration only, fusion without calibration and fusion with each profile,
drawn with pyqtgraph and saved with its ImageExporter. Used by ``magcal validate --plot``
(imported only then, so that ``magcal`` stays Qt-free); works under the offscreen platform.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyqtgraph as pg
from pyqtgraph.exporters import ImageExporter

from magcal.validation import ValidationReport

SIZE = (1200, 900)
ANGLES = ("roll", "pitch", "yaw")
REFERENCE_PEN = pg.mkPen("k", width=2, style=pg.QtCore.Qt.PenStyle.DashLine)


def continuous_yaw(yaw_deg: np.ndarray, like: np.ndarray) -> np.ndarray:
    """Unwrapped yaw, shifted by whole turns to lie nearest to ``like`` (the reference)."""
    unwrapped = np.degrees(_nan_unwrap(np.radians(yaw_deg)))
    turns = np.round(np.nanmedian(unwrapped - like) / 360.0) if np.isfinite(like).any() else 0
    return unwrapped - 360.0 * turns


def _nan_unwrap(angle: np.ndarray) -> np.ndarray:
    out = np.full_like(angle, np.nan)
    valid = np.isfinite(angle)
    out[valid] = np.unwrap(angle[valid])
    return out


def save_validation_plot(report: ValidationReport, path: str | Path) -> Path:
    """Draw the three angle plots of ``report`` into a PNG at ``path``."""
    pg.mkQApp("magcal validate")
    pg.setConfigOptions(antialias=True, background="w", foreground="k")
    layout = pg.GraphicsLayoutWidget()
    layout.resize(*SIZE)
    reference = report.reference_euler_deg.copy()
    reference[:, 2] = continuous_yaw(reference[:, 2], np.zeros(len(reference)))
    plots = []
    for axis, name in enumerate(ANGLES):
        plot = layout.addPlot(row=axis, col=0, title=f"{name} (deg)")
        plot.showGrid(x=True, y=True, alpha=0.3)
        if axis == 0:
            plot.addLegend(offset=(10, 5))
        curve = plot.plot(report.time, reference[:, axis], pen=REFERENCE_PEN, name="reference",
                          connect="finite")
        curve.setZValue(1)  # the reference stays visible on top of the estimates
        plots.append(plot)
    for index, row in enumerate(report.rows):
        pen = pg.mkPen(pg.intColor(index, hues=max(len(report.rows), 3)), width=1.5)
        angles = row.euler_deg.copy()
        angles[:, 2] = continuous_yaw(angles[:, 2], reference[:, 2])
        for axis, plot in enumerate(plots):
            plot.plot(report.time, angles[:, axis], pen=pen, name=row.name)
    plots[-1].setLabel("bottom", "time", units="s")
    plots[-1].setTitle("yaw (deg), constant heading offset to the reference removed")
    for plot in plots[1:]:
        plot.setXLink(plots[0])
    layout.show()  # lays the scene out (offscreen: nothing appears)
    exporter = ImageExporter(layout.scene())
    exporter.parameters()["width"] = SIZE[0]
    exporter.export(str(path))
    layout.close()
    return Path(path)
