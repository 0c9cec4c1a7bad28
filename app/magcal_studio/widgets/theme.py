"""Colours that work on dark and light palettes: taken from the palette's roles, plus a few
state colours used for text and outlines only (never as backgrounds)."""

from __future__ import annotations

import pyqtgraph as pg
from PySide6.QtGui import QColor, QPalette
from PySide6.QtWidgets import QApplication

STATE_COLOURS = {"pass": QColor(46, 160, 67), "ok": QColor(46, 160, 67),
                 "warn": QColor(210, 140, 0), "fail": QColor(215, 58, 73),
                 "error": QColor(215, 58, 73), "idle": None}
AXIS_PENS = ("#e4572e", "#29a36a", "#2e86de")  # x, y, z: distinguishable on dark and light
# Series of a comparison (Okabe-Ito, colour-blind safe, without its yellow: unreadable on white).
SERIES_COLOURS = ("#d55e00", "#e69f00", "#009e73", "#0072b2", "#cc79a7", "#56b4e9", "#999999")
AXIS_WIDTH_PX = 56  # stacked plots share one left-axis width, so their x axes line up


def palette_colour(role: QPalette.ColorRole) -> QColor:
    return QApplication.palette().color(role)


def state_colour(state: str) -> QColor:
    return STATE_COLOURS.get(state) or palette_colour(QPalette.ColorRole.WindowText)


def apply_plot_theme() -> None:
    """pyqtgraph follows the application palette (its default is a black background)."""
    pg.setConfigOptions(antialias=False, background=palette_colour(QPalette.ColorRole.Base),
                        foreground=palette_colour(QPalette.ColorRole.Text))


def series_pen(index: int, width: float = 1.5):
    return pg.mkPen(SERIES_COLOURS[index % len(SERIES_COLOURS)], width=width)


def align_left_axes(plots) -> None:
    """One left-axis width for plots stacked in a column (tick labels such as -1000 fit)."""
    for plot in plots:
        plot.getAxis("left").setWidth(AXIS_WIDTH_PX)


THEMES = ("light", "dark")


def apply_theme(app, name: str) -> None:
    """Fusion with a light or a dark palette (screenshots, ``--theme``); the plots follow."""
    from PySide6.QtGui import QColor
    app.setStyle("Fusion")
    if name == "dark":
        palette = QPalette(QColor(53, 53, 56))  # derives every role from a dark button colour
        for role, rgb in ((QPalette.ColorRole.Base, (30, 30, 32)),
                          (QPalette.ColorRole.Text, (220, 220, 220)),
                          (QPalette.ColorRole.WindowText, (220, 220, 220)),
                          (QPalette.ColorRole.ButtonText, (220, 220, 220)),
                          (QPalette.ColorRole.Highlight, (42, 130, 218))):
            palette.setColor(role, QColor(*rgb))
        disabled = QColor(125, 125, 128)  # greyed text: a disabled control must look disabled
        for role in (QPalette.ColorRole.Text, QPalette.ColorRole.WindowText,
                     QPalette.ColorRole.ButtonText):
            palette.setColor(QPalette.ColorGroup.Disabled, role, disabled)
    else:
        palette = app.style().standardPalette()
    app.setPalette(palette)
    apply_plot_theme()
