"""The paper's Figs. 3-5 for a validation report: roll, pitch and yaw over time and the
heading error.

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
    """Draw the angle plots of ``report`` (roll, pitch, yaw wrapped as the app draws them,
    and the heading error over time) into a PNG at ``path``."""
    from .figures import REFERENCE, WRAPPED, from_report, gaps_at_wraps
    pg.mkQApp("magcal validate")
    pg.setConfigOptions(antialias=True, background="w", foreground="k")
    layout = pg.GraphicsLayoutWidget()
    layout.resize(*SIZE)
    data = from_report(report)
    titles = [f"{name} (deg)" for name in ANGLES] + ["heading error (deg)"]
    plots = []
    for row, title in enumerate(titles):
        plot = layout.addPlot(row=row, col=0, title=title)
        plot.showGrid(x=True, y=True, alpha=0.3)
        if row == 0:
            plot.addLegend(offset=(10, 5))
        if plots:
            plot.setXLink(plots[0])
        plots.append(plot)
    for index, (name, angles) in enumerate(data.euler.items()):
        reference = name == REFERENCE
        pen = REFERENCE_PEN if reference else pg.mkPen(
            pg.intColor(index - 1, hues=max(len(report.rows), 3)), width=1.5)
        for axis, plot in enumerate(plots[:3]):
            t, y = ((data.time, angles[:, axis]) if axis not in WRAPPED
                    else gaps_at_wraps(data.time, angles[:, axis]))
            curve = plot.plot(t, y, pen=pen, name=name if axis == 0 else None,
                              connect="finite")
            curve.setZValue(1 if reference else 0)  # the reference on top of the estimates
        if name in data.heading_error:
            t, y = gaps_at_wraps(data.time, data.heading_error[name])  # no line at +-180
            plots[3].plot(t, y, pen=pen, connect="finite")
    plots[-1].setLabel("bottom", "time", units="s")
    plots[2].setTitle("yaw (deg), constant heading offset to the reference removed")
    layout.show()  # lays the scene out (offscreen: nothing appears)
    exporter = ImageExporter(layout.scene())
    exporter.parameters()["width"] = SIZE[0]
    exporter.export(str(path))
    layout.close()
    return Path(path)
