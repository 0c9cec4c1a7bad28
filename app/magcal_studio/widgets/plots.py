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
from .theme import AXIS_PENS, align_left_axes, palette_colour, series_pen

PARAMETERS = (("sensitivity", "sensitivity G (raw per unit field)"), ("offset", "offset B (raw)"))
LIVE_TITLES = ("sensitivity G", "offset B (raw)")  # the live plot is narrow: short titles
ANGLES = ("roll", "pitch", "yaw")


class _Stack(QWidget):
    """Plots stacked in a column, x-linked, with a common left-axis width; with
    ``legend_columns`` > 0, a legend row above them (a legend inside a plot would cover the curves)."""

    def __init__(self, titles, legend_columns: int = 0, parent=None):
        super().__init__(parent)
        self.layout_widget = pg.GraphicsLayoutWidget()
        self.legend = None
        if legend_columns:
            self.legend = pg.LegendItem(colCount=legend_columns, frame=False)
            self.layout_widget.addItem(self.legend, row=0, col=0)
        self.plots = []
        for row, title in enumerate(titles, 1):
            plot = self.layout_widget.addPlot(row=row, col=0, title=title)
            plot.showGrid(x=True, y=True, alpha=0.25)
            if self.plots:
                plot.setXLink(self.plots[0])
            self.plots.append(plot)
        align_left_axes(self.plots)
        layout = QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(self.layout_widget)

    def thin_long_curves(self) -> None:
        """Peak downsampling and clipping to the view: for curves of many thousand points."""
        for plot in self.plots:
            plot.setClipToView(True)
            plot.setDownsampling(mode="peak")

    def clear(self) -> None:
        for plot in self.plots:
            plot.clear()
        if self.legend is not None:
            self.legend.clear()

    def name_curve(self, curve, name: str) -> None:
        self.legend.addItem(curve, name)


class ConvergencePlot(_Stack):
    """Each method's parameters through its filter passes, with the +-1 sigma band."""

    def __init__(self, parent=None):
        super().__init__([title for _, title in PARAMETERS], legend_columns=3, parent=parent)
        self.thin_long_curves()
        self.plots[-1].setLabel("bottom", "filter pass (fraction of the recording)")

    def show_histories(self, calibrations: dict) -> None:
        self.clear()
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
                    curve = plot.plot(x, value[:, axis], pen=pen)
                    if key == "sensitivity":
                        self.name_curve(curve, f"{label} {'xyz'[axis]}")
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
        super().__init__(LIVE_TITLES, parent=parent)  # a few points: no clipping, no thinning
        self.plots[-1].setLabel("bottom", "motion time", units="s")
        self.curves = [[plot.plot(pen=pg.mkPen(AXIS_PENS[a], width=2), symbol="o",
                                  symbolSize=5, symbolPen=None, symbolBrush=AXIS_PENS[a])
                        for a in range(3)]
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
        super().__init__([f"{a} (deg)" for a in ANGLES], legend_columns=4, parent=parent)
        self.thin_long_curves()
        self.plots[-1].setLabel("bottom", "time", units="s")

    def show_estimates(self, time: np.ndarray, euler: dict[str, np.ndarray]) -> None:
        self.clear()
        like = euler.get("reference", np.zeros((len(time), 3)))[:, 2]
        like = np.where(np.isfinite(like), like, 0.0)
        estimates = [name for name in euler if name != "reference"]
        for name, angles in euler.items():
            angles = angles.copy()
            angles[:, 2] = continuous_yaw(angles[:, 2], like)
            reference = name == "reference"
            pen = (pg.mkPen(palette_colour(QPalette.ColorRole.Text), width=2,
                            style=pg.QtCore.Qt.PenStyle.DashLine) if reference
                   else series_pen(estimates.index(name)))
            curves = [plot.plot(time, angles[:, axis], pen=pen, connect="finite")
                      for axis, plot in enumerate(self.plots)]
            for curve in curves if reference else ():
                curve.setZValue(1)  # the reference stays visible on top of the estimates
            self.name_curve(curves[0], name)
