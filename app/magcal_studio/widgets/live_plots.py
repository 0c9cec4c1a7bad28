"""Live gyroscope, accelerometer and magnetometer plots, redrawn on a timer.

The curves are created once; every ``REDRAW_MS`` the latest window of samples is fetched from
the acquisition's ring buffer (without consuming it) and handed to ``setData``. pyqtgraph's
peak downsampling and clip-to-view keep a redraw cheap whatever the rate. The magnetometer's
curves join its own samples only (a lower-rate field leaves the other rows NaN).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QEvent, QObject, QTimer
from PySide6.QtWidgets import QDoubleSpinBox, QVBoxLayout, QWidget

from magcal.device import Samples

from .theme import AXIS_PENS, align_left_axes

REDRAW_MS = 30
CHANNELS = (("gyr", "gyroscope", "rad/s"), ("acc", "accelerometer", "m/s\u00b2"),
            ("mag", "magnetometer", "raw"))


class _PaintCounter(QObject):
    """Counts the frames a widget actually painted (for the redraw-rate benchmark)."""

    def __init__(self, parent):
        super().__init__(parent)
        self.frames = 0

    def eventFilter(self, obj, event) -> bool:
        if event.type() == QEvent.Type.Paint:
            self.frames += 1
        return False


class LivePlots(QWidget):
    """The three sensors' plots; ``window`` (the plotted seconds) is for the page to place."""

    def __init__(self, source: Callable[[float], Samples | None], parent=None,
                 window_s: float = 10.0):
        super().__init__(parent)
        self.source = source
        self.window = QDoubleSpinBox(minimum=1.0, maximum=120.0, value=window_s, suffix=" s",
                                     decimals=0, toolTip="Width of the plotted time window")
        self.layout_widget = pg.GraphicsLayoutWidget()
        self.curves: dict[str, list[pg.PlotDataItem]] = {}
        self.plots: list[pg.PlotItem] = []
        for row, (key, title, unit) in enumerate(CHANNELS):
            plot = self.layout_widget.addPlot(row=row, col=0, title=f"{title} ({unit})")
            plot.showGrid(x=True, y=True, alpha=0.25)
            plot.setDownsampling(auto=True, mode="peak")
            plot.setClipToView(True)
            # A fixed time axis (seconds before now): the axis is not re-laid out every frame.
            plot.enableAutoRange(x=False)
            plot.setMouseEnabled(x=False)
            if row < len(CHANNELS) - 1:
                plot.getAxis("bottom").setStyle(showValues=False)
            self.curves[key] = [plot.plot(pen=pg.mkPen(AXIS_PENS[i], width=1), name="xyz"[i])
                                for i in range(3)]
            self.plots.append(plot)
        self.plots[-1].setLabel("bottom", "time before now", units="s")
        align_left_axes(self.plots)
        self.window.valueChanged.connect(self._set_time_range)
        self._set_time_range(window_s)
        self.painted = _PaintCounter(self)
        self.layout_widget.viewport().installEventFilter(self.painted)
        layout = QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(self.layout_widget, 1)
        self.timer = QTimer(self, interval=REDRAW_MS, timeout=self.redraw)
        self.redraws = 0

    def _set_time_range(self, seconds: float) -> None:
        for plot in self.plots:
            plot.setXRange(-seconds, 0.0, padding=0.0)

    def showEvent(self, event) -> None:
        self.timer.start()
        super().showEvent(event)

    def hideEvent(self, event) -> None:
        self.timer.stop()
        super().hideEvent(event)

    def redraw(self) -> None:
        samples = self.source(self.window.value())
        if samples is None or not len(samples):
            return
        t = samples.time - samples.time[-1]  # seconds before now
        for key, curves in self.curves.items():
            values, times = getattr(samples, key), t
            if key == "mag":  # a lower-rate magnetometer: NaN rows would cut the curve apart
                has_field = np.isfinite(values).all(axis=1)
                values, times = values[has_field], t[has_field]
            for axis, curve in enumerate(curves):
                curve.setData(times, values[:, axis])
        self.redraws += 1
