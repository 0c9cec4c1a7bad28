"""pytest-qt harness for magcal studio: headless unless a display is present, settings and
the data directory isolated per test, windows closed (and their threads ended) after each."""

from __future__ import annotations

import os
from pathlib import Path

import pytest


@pytest.hookimpl(trylast=True)
def pytest_configure(config):
    """Offscreen only when there is no display once pytest-xvfb has had its turn: deciding
    at import time (this conftest loads before the plugins configure) ran every test
    offscreen, so the OpenGL view was never tested."""
    if not os.environ.get("DISPLAY"):
        os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")


pytest.importorskip("PySide6")
from PySide6.QtCore import QCoreApplication, QSettings, Qt  # noqa: E402

# As the application does: GL views share contexts (pyqtgraph caches shader programs).
QCoreApplication.setAttribute(Qt.ApplicationAttribute.AA_ShareOpenGLContexts)

from magcal_studio import settings as studio_settings  # noqa: E402
from magcal_studio.main_window import MainWindow  # noqa: E402
from magcal_studio.widgets.theme import apply_plot_theme  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
SCREENSHOTS = REPO / "artifacts" / "screenshots"
TIME_SCALE = 5.0  # the simulated motion runs 5x faster than real time


@pytest.fixture(autouse=True)
def isolated(tmp_path, monkeypatch, qapp):
    """QSettings and the data directory inside tmp_path."""
    QSettings.setDefaultFormat(QSettings.Format.IniFormat)
    QSettings.setPath(QSettings.Format.IniFormat, QSettings.Scope.UserScope,
                      str(tmp_path / "settings"))
    monkeypatch.setenv(studio_settings.DATA_DIR_ENV, str(tmp_path / "data"))
    qapp.setOrganizationName(studio_settings.ORGANISATION)
    qapp.setApplicationName(studio_settings.APPLICATION)
    apply_plot_theme()
    yield tmp_path


@pytest.fixture
def make_window(qtbot):
    """A factory of main windows on the simulated unit (closed at the end of the test)."""
    windows = []

    def make(keep_size: bool = False, **options) -> MainWindow:
        options.setdefault("time_scale", TIME_SCALE)
        options.setdefault("simulated", True)
        window = MainWindow(**options)
        qtbot.addWidget(window)
        if not keep_size:  # the remembered size otherwise; screenshots want a fixed one
            window.resize(1280, 860)
        window.show()
        windows.append(window)
        return window

    yield make
    for window in windows:
        window.close()
        assert not window.context.unit.is_connected
        assert window.context.jobs.pool.activeThreadCount() == 0


@pytest.fixture
def make_set_window(qtbot, tmp_path):
    """A factory of set windows on simulated units, recording under tmp_path (closed, their
    threads ended, at the end of the test)."""
    from magcal_studio.unit_set.window import UnitSetWindow
    windows = []

    def make(units: int = 3, **options) -> UnitSetWindow:
        options.setdefault("time_scale", TIME_SCALE)
        options.setdefault("recordings_root", tmp_path / "recordings")
        window = UnitSetWindow(units, **options)
        qtbot.addWidget(window)
        window.show()
        windows.append(window)
        return window

    yield make
    for window in windows:
        window.close()
        assert not any(unit.connected for unit in window.units)
        assert window.jobs.pool.waitForDone(30000)


@pytest.fixture
def dark_palette(qapp):
    """A dark Fusion palette for one test (the plots follow it), the previous one restored."""
    from PySide6.QtGui import QColor, QPalette
    previous_style, previous = qapp.style().name(), qapp.palette()
    qapp.setStyle("Fusion")
    palette = QPalette(QColor(53, 53, 56))  # derives every role from a dark button colour
    for role, rgb in ((QPalette.ColorRole.Base, (30, 30, 32)),
                      (QPalette.ColorRole.Text, (220, 220, 220)),
                      (QPalette.ColorRole.Highlight, (42, 130, 218))):
        palette.setColor(role, QColor(*rgb))
    qapp.setPalette(palette)
    apply_plot_theme()
    yield palette
    qapp.setStyle(previous_style)
    qapp.setPalette(previous)
    apply_plot_theme()


@pytest.fixture
def screenshot():
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)

    def save(widget, name: str) -> Path:
        path = SCREENSHOTS / f"{name}.png"
        assert widget.grab().save(str(path))
        return path

    return save
