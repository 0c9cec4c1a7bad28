"""Screenshots as a feature: drive the whole wizard on the simulated unit and save one PNG per
page and per results tab (``magcal-studio --self-test --screenshots DIR``).

The drive is a chain of checks on a timer (never a sleep, never ``processEvents``): each step
waits for what the operator would wait for (samples arriving, the hold-still step passing,
the motion being ready, the computation ending), then saves the picture and acts. Each picture
is checked for the faults a reader would see: a page wider than the window, a text cut off,
a blank 3D view. They are printed and make the exit status 1.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

from PySide6.QtCore import QElapsedTimer, QPoint, QTimer
from PySide6.QtGui import QImage, QPainter
from PySide6.QtOpenGLWidgets import QOpenGLWidget
from PySide6.QtWidgets import QAbstractButton, QComboBox, QLabel, QTabWidget, QWidget

STEP_MS = 100
STEP_TIMEOUT_MS = 120000
SUMMARY = "screenshots.json"  # the pictures and the problems found, for tests
SETTLE_MS = 400  # plots and the 3D view redraw on timers: let them draw before a picture


def tab_slug(text: str) -> str:
    """'Posture (Figs. 3-5)' -> 'posture', '3D replay' -> '3d', 'Table 1' -> 'table1'."""
    return re.sub(r"[^a-z0-9]", "", text.split("(")[0].lower()).replace("replay", "")


def grab(window: QWidget) -> QImage:
    """The window as shown, with OpenGL views drawn from their own framebuffers (a plain
    ``grab`` misses what they paint over the GL scene)."""
    image = window.grab().toImage()
    painter = QPainter(image)
    ratio = image.devicePixelRatio()
    for view in window.findChildren(QOpenGLWidget):
        if view.isVisible() and window.isAncestorOf(view):
            frame = view.grabFramebuffer()
            frame.setDevicePixelRatio(ratio)
            painter.drawImage(view.mapTo(window, QPoint(0, 0)), frame)
    painter.end()
    return image


def _clipped(widget: QWidget) -> bool:
    """A one-line text narrower than it needs (cut off or elided)."""
    if isinstance(widget, QLabel) and widget.wordWrap() and widget.text():
        return widget.height() < widget.heightForWidth(widget.width()) - 1  # lines cut off
    if isinstance(widget, QLabel):
        return bool(widget.text()) and widget.width() < widget.minimumSizeHint().width() - 1
    if isinstance(widget, QComboBox | QAbstractButton):  # a combo may shrink below its text
        return widget.width() < _needed(widget) - 1
    return False


def _needed(widget: QWidget) -> int:
    hint = widget.sizeHint() if isinstance(widget, QComboBox) else widget.minimumSizeHint()
    return hint.width()


def _describe(widget: QWidget) -> str:
    text = getattr(widget, "text", None) or getattr(widget, "currentText", None)
    text = text() if callable(text) else ""
    return f"{type(widget).__name__} {text[:40]!r}"


def layout_problems(window: QWidget, width: int) -> list[str]:
    """What a reader would see wrong in the window now."""
    problems = []
    if window.width() > width:
        problems.append(f"window {window.width()} px wide, wider than {width} px")
    page = window.stack.currentWidget()
    if page.minimumSizeHint().width() > window.stack.width():
        problems.append(f"page needs {page.minimumSizeHint().width()} px, has "
                        f"{window.stack.width()} px")
    for widget in window.findChildren(QWidget):
        if widget.isVisible() and window.isAncestorOf(widget) and _clipped(widget):
            problems.append(f"clipped: {_describe(widget)} ({widget.width()} px of "
                            f"{_needed(widget)})")
    return problems


def blank(image: QImage) -> bool:
    """One colour only (or nearly): nothing drawn."""
    small = image.scaled(64, 64)
    colours = {small.pixel(x, y) for x in range(small.width()) for y in range(small.height())}
    return len(colours) < 8


class ScreenshotDrive:
    """The wizard, step by step, on the simulated unit; ``done(code)`` at the end."""

    def __init__(self, window, directory: Path, width: int, on_done):
        self.window, self.directory, self.width = window, Path(directory), width
        self.on_done = on_done
        self.saved: list[Path] = []
        self.problems: list[str] = []
        self.clock = QElapsedTimer()
        self.steps = [self._connected, self._session, self._still, self._motion,
                      self._compute, self._results, self._saved, self._library]
        self.directory.mkdir(parents=True, exist_ok=True)

    def start(self) -> None:
        for dock in (self.window.library_dock, self.window.log_dock):
            dock.hide()  # the pages as a first start shows them, whatever was remembered
        self.clock.start()
        QTimer.singleShot(STEP_MS, self._tick)

    def _tick(self) -> None:
        try:
            if self.steps[0]():
                self.steps.pop(0)
                self.clock.restart()
        except Exception as exc:  # a broken step ends the drive with its reason
            self._finish(f"screenshots: step failed: {exc!r}")
            return
        if not self.steps:
            self._finish("")
        elif self.clock.elapsed() > STEP_TIMEOUT_MS:
            self._finish(f"screenshots: timed out in {self.steps[0].__name__.strip('_')}")
        else:
            QTimer.singleShot(STEP_MS, self._tick)

    def _finish(self, error: str) -> None:
        if error:
            self.problems.append(error)
        summary = {"pictures": [p.name for p in self.saved], "problems": self.problems,
                   "opengl": bool(self.window.findChildren(QOpenGLWidget))}
        (self.directory / SUMMARY).write_text(json.dumps(summary, indent=2) + "\n")
        for problem in self.problems:
            print(problem, file=sys.stderr)
        print(f"screenshots: {len(self.saved)} pictures in {self.directory}")
        self.on_done(1 if self.problems else 0)

    def shot(self, name: str) -> Path:
        path = self.directory / f"{name}.png"
        image = grab(self.window)
        image.save(str(path))
        self.saved.append(path)
        self.problems += [f"{name}: {p}" for p in layout_problems(self.window, self.width)]
        return path

    # -- steps: each returns True when done ---------------------------------------------------
    def _connected(self) -> bool:
        window = self.window
        if not (window.context.unit.stats().samples > 50 and
                window.connect_page.plots.redraws > 5):
            return False
        self.shot("connect")
        window.next_button.click()
        return True

    def _session(self) -> bool:
        page = self.window.session_page
        page.athlete.setText("A017")
        page.segment.set_segment("forearm", "right")
        if not page.unit_id.text():
            page.unit_id.setText("SIM-0001")
        self.shot("session")
        self.window.next_button.click()
        self._still_seen = False
        return True

    def _still(self) -> bool:
        window = self.window
        if window.stack.currentWidget() is window.still_page:
            if not self._still_seen and window.still_page.progress.value() > 20:
                self.shot("still")
                self._still_seen = True
            return False
        if not self._still_seen:
            self.shot("still")
        return window.stack.currentWidget() is window.motion_page

    def _motion(self) -> bool:
        motion = self.window.motion_page
        if not (motion.guidance and motion.guidance.ready and motion.live.time):
            return False
        self.shot("motion")
        motion.stop_button.click()
        self._compute_seen = False
        return True

    def _compute(self) -> bool:
        window = self.window
        if not self._compute_seen and window.stack.currentWidget() is window.compute_page:
            if window.compute_page.progress.value() > 0:
                self.shot("compute")
                self._compute_seen = True
        if window.stack.currentWidget() is not window.results_page:
            return False
        if not self._compute_seen:
            self.shot("compute")
        self._tab = 0
        self._settled = False
        return True

    def _results(self) -> bool:
        """One picture per results tab, each after its plots have drawn."""
        tabs: QTabWidget = self.window.results_page.tabs
        if self._tab >= tabs.count():
            return True
        if not self._settled:
            tabs.setCurrentIndex(self._tab)
            if tab_slug(tabs.tabText(self._tab)) == "3d":
                page = self.window.results_page
                page.frame.setValue(page.frame.maximum() // 2)
            self._settled = True
            self._wait = QElapsedTimer()
            self._wait.start()
            return False
        if self._wait.elapsed() < SETTLE_MS:
            return False
        name = f"results-{tab_slug(tabs.tabText(self._tab))}"
        path = self.shot(name)
        if name == "results-3d":
            view = self.window.results_page.orientation
            picture = view.grabFramebuffer() if isinstance(view, QOpenGLWidget) else \
                view.grab().toImage()
            if blank(picture):
                self.problems.append(f"{path.name}: the 3D view is blank")
        self._tab += 1
        self._settled = False
        return False

    def _saved(self) -> bool:
        """Every method saved to the library: the export bar with what was saved."""
        results = self.window.results_page
        results.tabs.setCurrentIndex(0)
        results.all_methods.setChecked(True)
        results.save_profiles()
        self.shot("results-saved")
        return True

    def _library(self) -> bool:
        """The library dock open, two profiles of this unit selected for comparison."""
        window = self.window
        window.library_dock.show()
        library = window.library
        library.refresh()
        unit = library.tree.topLevelItem(0)
        if unit is not None:
            for index in range(min(2, unit.childCount())):
                unit.child(index).setSelected(True)
        self.shot("library")
        window.library_dock.hide()  # not remembered open for the next run
        return True
