"""Result plots: parameter convergence, live method-1 estimates, posture over time (Figs. 3-5).

The data come computed from :mod:`magcal` (calibration histories, posture estimates); these
widgets only lay them out.
"""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtGui import QPalette
from PySide6.QtWidgets import QVBoxLayout, QWidget

from ..report_plot import continuous_yaw
from .theme import AXIS_PENS, palette_colour, series_pen

PARAMETERS = (("sensitivity", "sensitivity G (raw per unit field)"), ("offset", "offset b (raw)"))
ANGLES = ("roll", "pitch", "yaw")


def _stacked(rows: int, titles, parent=None) -> tuple[pg.GraphicsLayoutWidget, list]:
    layout = pg.GraphicsLayoutWidget(parent)
    plots = []
    for row, title in enumerate(titles):
        plot = layout.addPlot(row=row, col=0, title=title)
        plot.showGrid(x=True, y=True, alpha=0.25)
        plot.setClipToView(True)
        plot.setDownsampling(mode="peak")
        if plots:
            plot.setXLink(plots[0])
        plots.append(plot)
    return layout, plots


class _Stack(QWidget):
    def __init__(self, titles, parent=None):
        super().__init__(parent)
        self.layout_widget, self.plots = _stacked(len(titles), titles)
        layout = QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(self.layout_widget)

    def clear(self) -> None:
        for plot in self.plots:
            plot.clear()
            if plot.legend:
                plot.legend.clear()


class ConvergencePlot(_Stack):
    """Each method's parameters through its filter passes, with the +-1 sigma band."""

    def __init__(self, parent=None):
        super().__init__([title for _, title in PARAMETERS], parent)
        self.plots[-1].setLabel("bottom", "filter pass (fraction of the recording)")

    def show_histories(self, calibrations: dict) -> None:
        self.clear()
        self.plots[0].addLegend(offset=(-10, 5))
        styles = (pg.QtCore.Qt.PenStyle.SolidLine, pg.QtCore.Qt.PenStyle.DashLine,
                  pg.QtCore.Qt.PenStyle.DotLine)
        ranges: dict[str, list[float]] = {}
        for index, (label, cal) in enumerate(calibrations.items()):
            history = cal.history
            if not history:
                continue
            time = np.asarray(history["time_s"])
            x = np.asarray(history["pass"]) - 1 + (time - time.min()) / max(np.ptp(time), 1e-9)
            for plot, (key, _) in zip(self.plots, PARAMETERS):
                value, sigma = np.asarray(history[key]), np.asarray(history[f"{key}_sigma"])
                ranges.setdefault(key, []).extend(np.percentile(value, [1, 99]))
                for axis in range(3):
                    pen = pg.mkPen(AXIS_PENS[axis], width=1.5, style=styles[index % 3])
                    name = f"{label} {'xyz'[axis]}" if key == "sensitivity" else None
                    plot.plot(x, value[:, axis], pen=pen, name=name)
                    fill = pg.mkColor(AXIS_PENS[axis])
                    fill.setAlpha(40)
                    plot.addItem(pg.FillBetweenItem(
                        plot.plot(x, value[:, axis] + sigma[:, axis], pen=None),
                        plot.plot(x, value[:, axis] - sigma[:, axis], pen=None), brush=fill))
        for plot, (key, _) in zip(self.plots, PARAMETERS):
            if key in ranges:  # the estimates, not the huge +-1 sigma bands of the first steps
                low, high = min(ranges[key]), max(ranges[key])
                pad = max(0.05 * (high - low), 1e-3 * abs(high))
                plot.setYRange(low - pad, high + pad)


class LiveEstimatePlot(_Stack):
    """Method 1's estimates, re-run on the motion so far, against elapsed time."""

    def __init__(self, parent=None):
        super().__init__([title for _, title in PARAMETERS], parent)
        self.plots[-1].setLabel("bottom", "motion time", units="s")
        self.curves = [[plot.plot(pen=pg.mkPen(AXIS_PENS[a], width=1.5), symbol="o",
                                  symbolSize=4, symbolBrush=AXIS_PENS[a]) for a in range(3)]
                       for plot in self.plots]
        self.reset()

    def reset(self) -> None:
        self.time: list[float] = []
        self.values = {key: [] for key, _ in PARAMETERS}
        for curves in self.curves:
            for curve in curves:
                curve.setData([], [])

    def add(self, elapsed_s: float, calibration) -> None:
        self.time.append(elapsed_s)
        self.values["sensitivity"].append(calibration.sensitivity)
        self.values["offset"].append(calibration.offset)
        for curves, (key, _) in zip(self.curves, PARAMETERS):
            values = np.array(self.values[key])
            for axis, curve in enumerate(curves):
                curve.setData(self.time, values[:, axis])


class PosturePlot(_Stack):
    """Roll, pitch and yaw over time for each estimator (the paper's Figs. 3-5)."""

    def __init__(self, parent=None):
        super().__init__([f"{a} (deg)" for a in ANGLES], parent)
        self.plots[-1].setLabel("bottom", "time", units="s")

    def show_estimates(self, time: np.ndarray, euler: dict[str, np.ndarray]) -> None:
        self.clear()
        self.plots[0].addLegend(offset=(-10, 5))
        like = euler.get("reference", np.zeros((len(time), 3)))[:, 2]
        like = np.where(np.isfinite(like), like, 0.0)
        for index, (name, angles) in enumerate(euler.items()):
            angles = angles.copy()
            angles[:, 2] = continuous_yaw(angles[:, 2], like)
            pen = (pg.mkPen(palette_colour(QPalette.ColorRole.Text), width=2,
                            style=pg.QtCore.Qt.PenStyle.DashLine) if name == "reference"
                   else series_pen(index, len(euler)))
            for axis, plot in enumerate(self.plots):
                plot.plot(time, angles[:, axis], pen=pen, name=name if axis == 0 else None,
                          connect="finite")
