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


def palette_colour(role: QPalette.ColorRole) -> QColor:
    return QApplication.palette().color(role)


def state_colour(state: str) -> QColor:
    return STATE_COLOURS.get(state) or palette_colour(QPalette.ColorRole.WindowText)


def apply_plot_theme() -> None:
    """pyqtgraph follows the application palette (its default is a black background)."""
    pg.setConfigOptions(antialias=False, background=palette_colour(QPalette.ColorRole.Base),
                        foreground=palette_colour(QPalette.ColorRole.Text))


def series_pen(index: int, count: int, width: float = 1.5):
    return pg.mkPen(pg.intColor(index, hues=max(count, 3)), width=width)
