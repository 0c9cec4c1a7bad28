"""Result plots: parameter convergence, live method-1 estimates, posture over time (Figs. 3-5).

The data come computed from :mod:`magcal` (calibration histories, posture estimates); these
widgets only lay them out.
"""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt, Signal
from PySide6.QtGui import QFont, QFontMetricsF, QIcon, QPainter, QPalette, QPen, QPixmap
from PySide6.QtWidgets import (
    QHBoxLayout,
    QLabel,
    QListWidget,
    QListWidgetItem,
    QVBoxLayout,
    QWidget,
)

from .. import figures
from .theme import AXIS_PENS, SERIES_COLOURS, align_left_axes, palette_colour

PARAMETERS = (("sensitivity", "sensitivity G (raw per unit field)"), ("offset", "offset B (raw)"))
#: The live plot is small: no titles (at 1024x640 they took the plots' height), short y
#: labels that fit a plot's height (two long ones overlapped), the latest values and what
#: the curves are in a wrapped line below the plots (in a title they were cut off).
LIVE_LABELS = ("\u0394G (%)", "\u0394B (%)")
LIVE_NAMES = ("sensitivity G", "offset B")
ANGLES = figures.ANGLES
LEGEND_ROW_PX = 22
TICK_LABEL_GAP = 1.6  # tick labels of a sparse axis: this many text heights apart at least


class _Stack(QWidget):
    """Plots stacked in a column, x-linked, with a common left-axis width; with
    ``legend_columns`` > 0, a legend row above them (a legend inside a plot would cover the
    curves)."""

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
            for plot, (key, _) in zip(self.plots, PARAMETERS, strict=False):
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
        for plot, (key, _) in zip(self.plots, PARAMETERS, strict=False):
            if key in ranges:  # the estimates, not the huge +-1 sigma bands of the first steps
                low, high = min(ranges[key]), max(ranges[key])
                pad = max(0.05 * (high - low), 1e-3 * abs(high))
                plot.setYRange(low - pad, high + pad)


class SparseAxis(pg.AxisItem):
    """An axis whose tick labels stay at least :data:`TICK_LABEL_GAP` text heights apart
    (pyqtgraph spaces ticks by the axis length alone: on a 50 px plot they overlapped)."""

    def __init__(self, orientation, **options):
        super().__init__(orientation, **options)
        self.setStyle(hideOverlappingLabels=True)  # none past the ends, over the next plot's

    def tickSpacing(self, minVal, maxVal, size):
        levels = super().tickSpacing(minVal, maxVal, size)
        height = QFontMetricsF(self.style["tickFont"] or self.font()).height()
        least = (maxVal - minVal) * TICK_LABEL_GAP * height / max(size, 1.0)
        kept = [(spacing, offset) for spacing, offset in levels if spacing >= least]
        if kept or least <= 0:
            return kept
        power = 10.0 ** np.floor(np.log10(least))
        return [(next(power * m for m in (1, 2, 5, 10) if power * m >= least), 0)]


class LiveEstimatePlot(_Stack):
    """Method 1's estimates, re-run on the motion so far, against elapsed time."""

    WAITING = ("Method 1 runs every few seconds once the motion so far can be calibrated; "
               "its estimates appear here.")

    def __init__(self, parent=None):
        # a few points: no clipping, no thinning; a legend row names the axes
        super().__init__([None] * len(LIVE_LABELS), legend_columns=3, parent=parent)
        self.plots[-1].setLabel("bottom", "motion time", units="s")
        for plot, label in zip(self.plots, LIVE_LABELS, strict=True):
            plot.setAxisItems({"left": SparseAxis("left")})  # short plots: labels overlapped
            plot.setLabel("left", label)
            plot.getAxis("left").enableAutoSIPrefix(False)
        align_left_axes(self.plots)
        self.plots[0].getAxis("bottom").setStyle(showValues=False)  # one time axis: below
        self.curves = [[plot.plot(pen=pg.mkPen(AXIS_PENS[a], width=2), symbol="o",
                                  symbolSize=5, symbolPen=None, symbolBrush=AXIS_PENS[a])
                        for a in range(3)]
                       for plot in self.plots]
        for axis, curve in enumerate(self.curves[0]):
            self.name_curve(curve, "xyz"[axis])
        self.layout_widget.ci.layout.setRowFixedHeight(0, LEGEND_ROW_PX)  # one line: x y z
        self.waiting = QLabel(self.WAITING, wordWrap=True)
        self.waiting.setAlignment(Qt.AlignmentFlag.AlignCenter)
        self.layout().addWidget(self.waiting)
        self.latest = QLabel(toolTip="\u0394G, \u0394B: each estimate's change to the latest "
                             "one, in %; below the plots the latest values, x / y / z")
        self.layout().addWidget(self.latest)
        self.reset()

    def reset(self) -> None:
        self.time: list[float] = []
        self.values = {key: [] for key, _ in PARAMETERS}
        for curves in self.curves:
            for curve in curves:
                curve.setData([], [])
        self.layout_widget.hide()  # no empty 0..1 axes before the first estimate
        self.latest.clear()
        self.latest.hide()
        self.waiting.show()

    def add(self, elapsed_s: float, calibration) -> None:
        self.layout_widget.show()
        self.waiting.hide()
        self.time.append(elapsed_s)
        self.values["sensitivity"].append(calibration.sensitivity)
        self.values["offset"].append(calibration.offset)
        # Three axes hundreds of units apart make flat lines on one scale: each estimate is
        # drawn as its change to the latest one (in %), which shows it settle; the latest
        # values themselves are in the title.
        texts = []
        for curves, name, (key, _) in zip(self.curves, LIVE_NAMES, PARAMETERS, strict=True):
            values = np.array(self.values[key])
            latest = values[-1]
            texts.append(f"{name} = {' / '.join(f'{v:.1f}' for v in latest)}")
            change = 100 * (values - latest) / np.where(np.abs(latest) > 0, np.abs(latest), 1)
            for axis, curve in enumerate(curves):
                curve.setData(self.time, change[:, axis])
        self.latest.setText("\n".join(texts))  # one line each: never wrapped over the plots
        self.latest.show()


def _swatch(colour, dashed: bool = False) -> QIcon:
    """A short line in the series' colour, for the series list."""
    pixmap = QPixmap(24, 12)
    pixmap.fill(Qt.GlobalColor.transparent)
    painter = QPainter(pixmap)
    painter.setPen(QPen(colour, 3, Qt.PenStyle.DashLine if dashed else Qt.PenStyle.SolidLine))
    painter.drawLine(1, 6, 23, 6)
    painter.end()
    return QIcon(pixmap)


class PosturePlot(QWidget):
    """Roll, pitch and yaw over time for each estimator against the reference (the paper's
    Figs. 3-5) and the heading error over time; a checkable list shows and hides series; a
    time cursor (drag it) is shared with the 3D replay."""

    cursor_moved = Signal(float)   # seconds
    series_toggled = Signal()

    def __init__(self, parent=None):
        super().__init__(parent)
        titles = [f"{a} (deg)" for a in ANGLES] + ["heading error (deg)"]
        self.stack = _Stack(titles)
        self.stack.thin_long_curves()
        self.plots = self.stack.plots
        self.layout_widget = self.stack.layout_widget
        self.plots[-1].setLabel("bottom", "time", units="s")
        self.title = QLabel(wordWrap=True)
        self.series = QListWidget(toolTip="Tick a series to show it (also in the 3D replay)")
        self.series.itemChanged.connect(self._toggled)
        self.series.setSizeAdjustPolicy(QListWidget.SizeAdjustPolicy.AdjustToContents)
        self.cursors = []
        for plot in self.plots:
            line = pg.InfiniteLine(angle=90, movable=True, pen=pg.mkPen(
                palette_colour(QPalette.ColorRole.Highlight), width=1.5))
            line.sigPositionChanged.connect(self._cursor_dragged)
            plot.addItem(line, ignoreBounds=True)
            self.cursors.append(line)
        self.curves: dict[str, list] = {}
        self.figures = None
        self.side_panel = QWidget()
        side = QVBoxLayout(self.side_panel)
        side.setContentsMargins(0, 0, 0, 0)
        side.addWidget(QLabel("Series"))
        side.addWidget(self.series, 1)
        right = QVBoxLayout()
        right.addWidget(self.title)
        right.addWidget(self.stack, 1)
        layout = QHBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(self.side_panel)
        layout.addLayout(right, 1)

    def colour(self, name: str):
        if name == figures.REFERENCE:
            return palette_colour(QPalette.ColorRole.Text)
        return pg.mkColor(SERIES_COLOURS[self.figures.estimators.index(name)
                                         % len(SERIES_COLOURS)])

    def show_figures(self, data) -> None:
        """Draw a :class:`magcal_studio.figures.PostureFigures`."""
        self.figures = data
        for plot in self.plots:
            for item in list(plot.listDataItems()):
                plot.removeItem(item)
        self.curves = {}
        self.series.blockSignals(True)
        self.series.clear()
        what = "against the reference" if data.has_reference else "(no reference)"
        self.title.setText(f"{data.source}: roll, pitch and yaw per estimator {what}; "
                           "roll and yaw wrapped around the reference's mean, heading offset "
                           "removed" if data.has_reference else
                           f"{data.source}: roll, pitch and yaw per estimator (no reference: "
                           "no heading error)")
        for name, angles in data.euler.items():
            self._add_series(name, angles)
        self.series.blockSignals(False)
        self.plots[-1].setVisible(data.has_reference)
        self.set_cursor(0.0)
        for plot in self.plots:
            plot.enableAutoRange()

    def _add_series(self, name: str, angles: np.ndarray) -> None:
        reference = name == figures.REFERENCE
        colour = self.colour(name)
        pen = pg.mkPen(colour, width=2 if reference else 1.5,
                       style=Qt.PenStyle.DashLine if reference else Qt.PenStyle.SolidLine)
        time = self.figures.time
        curves = []
        for axis, plot in enumerate(self.plots[:3]):
            t, y = ((time, angles[:, axis]) if axis not in figures.WRAPPED
                    else figures.gaps_at_wraps(time, angles[:, axis]))
            curves.append(plot.plot(t, y, pen=pen, connect="finite"))
        if name in self.figures.heading_error:
            t, y = figures.gaps_at_wraps(time, self.figures.heading_error[name])  # at +-180
            curves.append(self.plots[3].plot(t, y, pen=pen, connect="finite"))
        for curve in curves if reference else ():
            curve.setZValue(1)  # the reference stays visible on top of the estimates
        self.curves[name] = curves
        item = QListWidgetItem(_swatch(colour, reference), name)
        item.setFlags(item.flags() | Qt.ItemFlag.ItemIsUserCheckable)
        item.setCheckState(Qt.CheckState.Checked)
        self.series.addItem(item)

    def for_print(self, font_px: int) -> None:
        """Only the figures, on white, with ``font_px`` type: no series list, no cursor, no
        title line (the report paints the legend and writes the caption)."""
        self.side_panel.hide()
        self.title.hide()
        for line in self.cursors:
            line.hide()
        self.layout_widget.setBackground("w")
        font = QFont(self.font())
        font.setPixelSize(font_px)
        for plot, title in zip(self.plots, [f"{a} (deg)" for a in ANGLES]
                               + ["heading error (deg)"], strict=True):
            plot.setTitle(title, size=f"{font_px}px", color="k")
            for name in ("left", "bottom"):
                axis = plot.getAxis(name)
                axis.setStyle(tickFont=font)
                axis.setPen("k")
                axis.setTextPen("k")
                axis.label.setFont(font)
        for curve in self.curves.get(figures.REFERENCE, ()):  # black on white, any theme
            curve.setPen(pg.mkPen("k", width=2, style=Qt.PenStyle.DashLine))

    def shown(self) -> list[str]:
        """The ticked series, in list order."""
        items = (self.series.item(i) for i in range(self.series.count()))
        return [i.text() for i in items if i.checkState() == Qt.CheckState.Checked]

    def set_shown(self, names) -> None:
        for i in range(self.series.count()):
            item = self.series.item(i)
            item.setCheckState(Qt.CheckState.Checked if item.text() in names
                               else Qt.CheckState.Unchecked)

    def _toggled(self, item) -> None:
        visible = item.checkState() == Qt.CheckState.Checked
        for curve in self.curves.get(item.text(), ()):
            curve.setVisible(visible)
        self.series_toggled.emit()

    def set_cursor(self, seconds: float) -> None:
        for line in self.cursors:
            line.blockSignals(True)
            line.setValue(seconds)
            line.blockSignals(False)

    def _cursor_dragged(self, line) -> None:
        self.set_cursor(line.value())
        self.cursor_moved.emit(float(line.value()))
