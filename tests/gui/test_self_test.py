"""A self-test that is a test: it leaves the user's library, recordings and window geometry
alone, and its clipping check reports what a person sees cut off or overlapping (each check
shown catching its fault on a small widget made to have it)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QRectF, Qt
from PySide6.QtGui import QPainter
from PySide6.QtWidgets import QLabel, QVBoxLayout, QWidget

from magcal_studio import screenshots


def _tree(folder: Path) -> dict[str, tuple[int, int]]:
    """Every file under ``folder`` with its size and modification time."""
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns)
            for p in folder.rglob("*") if p.is_file()}


def test_self_test_screenshots_touch_nothing_of_the_users(tmp_path):
    home = tmp_path / "home"
    config, data, library = home / ".config", home / ".local" / "share", tmp_path / "library"
    remembered = config / "magcal" / "magcal-studio.conf"
    remembered.parent.mkdir(parents=True)
    remembered.write_text("[window]\ngeometry=@ByteArray(remembered)\n")
    (library / "profiles").mkdir(parents=True)
    (library / "profiles" / "lab.json").write_text("{}\n")
    before = {folder: _tree(folder) for folder in (home, library)}
    env = {**os.environ, "HOME": str(home), "XDG_CONFIG_HOME": str(config),
           "XDG_DATA_HOME": str(data), "MAGCAL_DATA_DIR": str(library),
           "QT_QPA_PLATFORM": "offscreen"}
    # time scale 5, not 10: on a loaded machine the faster simulated unit can stall into a
    # gap that refuses the recording, and the drive would end before saving profiles
    done = subprocess.run([sys.executable, "-m", "magcal_studio", "--self-test", "--screenshots",
                           str(tmp_path / "shots"), "--window-size", "1024x640",
                           "--time-scale", "5"], env=env, capture_output=True, text=True,
                          timeout=900)
    assert (tmp_path / "shots" / "results-saved.png").exists(), done.stderr
    for folder, files in before.items():
        assert _tree(folder) == files, f"the self-test changed {folder}"


def test_window_size_of_a_self_test_is_not_remembered(tmp_path):
    """After ``--self-test --window-size 1024x640`` a normal launch opened at 1127x684."""
    from PySide6.QtCore import QSettings

    from magcal_studio import settings
    isolated = tmp_path / "self-test"
    original = settings._isolated_file
    remembered = settings.settings().value("window/geometry")
    try:
        settings.isolate(isolated)
        settings.settings().setValue("window/geometry", b"self-test")
        settings.settings().sync()
    finally:
        settings._isolated_file = original
        os.environ[settings.DATA_DIR_ENV] = str(tmp_path / "data")  # the fixture's own
    assert QSettings(str(isolated / "magcal-studio.ini"), QSettings.Format.IniFormat).value(
        "window/geometry") == b"self-test"
    assert settings.settings().value("window/geometry") == remembered  # as it was


# -- each check on a widget made to have its fault --------------------------------------------
class Captioned(QWidget):
    """Paints a caption centred in its full width, as the segment picture did."""

    def paintEvent(self, event):
        painter = QPainter(self)
        painter.drawText(QRectF(0, self.height() - 20, self.width(), 20),
                         Qt.AlignmentFlag.AlignCenter, "sensor on the right forearm")
        painter.end()


def _shown(qtbot, widget: QWidget, width: int, height: int) -> QWidget:
    """``widget`` shown at that size in a window of its own (the checks look at a window's
    descendants)."""
    window = QWidget()
    QVBoxLayout(window).addWidget(widget)
    qtbot.addWidget(window)
    window.resize(width, height)
    window.show()
    qtbot.waitExposed(window)
    return window


def test_painted_text_wider_than_its_place_is_reported(qtbot):
    narrow = _shown(qtbot, Captioned(), 120, 80)
    assert any("sensor on the right forearm" in p
               for p in screenshots.painted_text_problems(narrow))
    wide = _shown(qtbot, Captioned(), 400, 80)
    assert screenshots.painted_text_problems(wide) == []


def test_plot_titles_cut_off_and_stacked_y_labels_overlapping_are_reported(qtbot):
    view = pg.GraphicsLayoutWidget()
    for row in range(2):
        plot = view.addPlot(row=row, col=0, title="sensitivity G = 236.0 / 211.9 / 258.2")
        plot.setLabel("left", "change to latest", units="%")
        plot.plot(np.arange(5.0), np.arange(5.0))
    window = _shown(qtbot, view, 220, 150)
    problems = screenshots.plot_text_problems(window)
    assert any("cut off" in p and "sensitivity G" in p for p in problems), problems
    assert any("overlap" in p and "change to latest" in p for p in problems), problems


def test_tick_labels_drawn_over_each_other_are_reported(qtbot):
    view = pg.GraphicsLayoutWidget()
    plot = view.addPlot()
    plot.plot([1.0], [0.0], symbol="o")  # one estimate: pyqtgraph shows -0.5 .. 0.5
    window = _shown(qtbot, view, 300, 80)  # a 50 px axis: ticks 0.2 apart, 10 px
    assert any("tick labels overlap" in p for p in screenshots.tick_label_problems(window))


def test_widgets_of_one_layout_drawn_over_each_other_are_reported(qtbot):
    box = QWidget()
    layout = QVBoxLayout(box)
    first, second = QLabel("first"), QLabel("second")
    layout.addWidget(first)
    layout.addWidget(second)
    window = _shown(qtbot, box, 200, 100)
    assert screenshots.overlapping_widgets(window) == []
    second.setGeometry(first.geometry().translated(0, 5))  # as a squeezed layout leaves them
    assert screenshots.overlapping_widgets(window)


def _save_two_profiles() -> None:
    """Two profiles of one unit in the (test's own) library."""
    from magcal.calibration import calibrate
    from magcal.library import save_to_library
    from magcal.profile import build_profile
    from magcal.simulate import SimulationConfig, simulate
    recording, _ = simulate(SimulationConfig(duration_s=40.0), seed=2)
    for method in ("1", "ellipsoid"):
        save_to_library(build_profile(calibrate(recording, method=method),
                                      sensor={"unit_id": "SIM-0001"}))


def _compare_two_profiles(window, qtbot) -> None:
    """Open the library dock and select both profiles: it shows their comparison."""
    window.library_dock.show()
    window.library.refresh()
    unit = window.library.tree.topLevelItem(0)
    for index in range(2):
        unit.child(index).setSelected(True)
    qtbot.waitUntil(lambda: "B - A" in window.library.details.toPlainText())


def test_a_library_comparison_is_shown_whole(make_window, qtbot):
    """The comparison of two profiles ran off the side of the library dock at 1280x800."""
    _save_two_profiles()
    window = make_window(autoconnect=False)
    window.resize(1280, 800)
    _compare_two_profiles(window, qtbot)
    # what a person sees once the dock's layout has settled (on a loaded machine the check
    # could run between the comparison's text and the tree's column resize)
    qtbot.waitUntil(lambda: screenshots.view_text_problems(window) == [], timeout=3000)


def test_the_library_dock_fits_beside_a_page_of_a_1024_px_window(make_window, qtbot):
    """Docked beside the pages of a 1024x640 window, the library's comparison widened the
    window by 110 px: the step list shows numbers only then, the dock takes the width."""
    _save_two_profiles()
    window = make_window(autoconnect=False)
    window.go(1)  # the session page
    screenshots.settle_layouts()
    window.resize(1024, 640)
    qtbot.waitUntil(lambda: window.width() == 1024)
    _compare_two_profiles(window, qtbot)
    screenshots.settle_layouts()
    assert window.width() == 1024
    assert window.steps.compact and window.steps.item(1).toolTip() == "2. Session details"
    assert screenshots.layout_problems(window, 1024) == []  # the comparison shown whole
    window.library_dock.hide()
    qtbot.waitUntil(lambda: not window.steps.compact)  # room again for the steps' names
    assert window.steps.item(1).text() == "2. Session details"


def test_the_live_plots_sparse_axis_keeps_its_tick_labels_apart(qtbot):
    from magcal_studio.widgets.plots import SparseAxis
    view = pg.GraphicsLayoutWidget()
    plot = view.addPlot(axisItems={"left": SparseAxis("left")})
    plot.plot([1.0], [0.0], symbol="o")
    window = _shown(qtbot, view, 300, 80)  # as in the test above, where they overlapped
    assert screenshots.tick_label_problems(window) == []
