"""Screenshots as a feature: drive the whole wizard on the simulated unit and save one PNG per
page and per results tab (``magcal-studio --self-test --screenshots DIR``).

The drive is a chain of checks on a timer (never a sleep, never ``processEvents``): each step
waits for what the operator would wait for (samples arriving, the hold-still step passing,
the motion being ready, the computation ending), then saves the picture and acts. Each picture
is checked for the faults a reader would see: a page wider than the window, a label elided,
text a widget paints running out of its place, plot titles, legends and axis labels cut off or
over each other, column titles elided, a blank 3D view. They are printed and make the exit status 1.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

from PySide6.QtCore import QElapsedTimer, QPoint, QPointF, QRect, QRectF, Qt, QTimer
from PySide6.QtGui import QFontMetricsF, QImage, QPainter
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


# -- text a person sees cut off or overlapping ----------------------------------------------------
def painted_text_problems(window: QWidget) -> list[str]:
    """Text that widgets paint themselves (a caption, a hemisphere's name) wider than the
    rectangle it is given or running off its widget: every ``QPainter.drawText`` made from
    Python while the window is drawn once."""
    calls = []
    original = QPainter.drawText

    def recording(painter, *args):
        device = painter.device()
        if isinstance(device, QWidget) and args and isinstance(args[-1], str):
            calls.append((device, painter.transform(), QFontMetricsF(painter.font()), args))
        return original(painter, *args)

    QPainter.drawText = recording
    try:
        window.grab()
    finally:
        QPainter.drawText = original
    problems = []
    for device, transform, metrics, args in calls:
        text = args[-1]
        if not text.strip() or not (device.isVisible() and window.isAncestorOf(device)):
            continue
        if isinstance(args[0], QRectF | QRect):
            given = QRectF(args[0])
            needed = metrics.boundingRect(given, int(args[1]), text)
            cut = needed.width() > given.width() + 1 or needed.height() > given.height() + 1
        else:
            point = QPointF(*args[:2]) if len(args) == 3 else QPointF(args[0])
            needed = QRectF(point.x(), point.y() - metrics.ascent(),
                            metrics.horizontalAdvance(text), metrics.height())
            cut = False
        shown = transform.mapRect(needed)
        if cut or not QRectF(device.rect()).adjusted(-1, -1, 1, 1).contains(shown):
            problems.append(f"painted text cut off: {text[:40]!r} in "
                            f"{type(device).__name__} ({device.width()} px wide, needs "
                            f"{shown.width():.0f})")
    return problems


def plot_text_problems(window: QWidget) -> list[str]:
    """In every plot view: titles, legend entries and axis labels that run out of the view or
    over each other, and a plot layout wider or taller than its view (cut at the side)."""
    import pyqtgraph as pg
    from PySide6.QtWidgets import QGraphicsTextItem
    problems = []
    for view in window.findChildren(pg.GraphicsView):
        if not (view.isVisible() and window.isAncestorOf(view)):
            continue
        visible = view.mapToScene(view.viewport().rect()).boundingRect().adjusted(-1, -1, 1, 1)
        central = getattr(view, "centralWidget", None)
        if central is not None:
            needed = central.effectiveSizeHint(Qt.SizeHint.MinimumSize)
            if needed.width() > visible.width() + 2 or needed.height() > visible.height() + 2:
                problems.append(f"plots need {needed.width():.0f}x{needed.height():.0f} px, "
                                f"the view has {view.viewport().width()}x"
                                f"{view.viewport().height()}")
        texts = [item for item in view.scene().items() if isinstance(item, QGraphicsTextItem)
                 and item.isVisible() and item.toPlainText().strip()]
        boxes = [item.sceneBoundingRect() for item in texts]
        for item, box in zip(texts, boxes, strict=True):
            if not visible.contains(box):
                problems.append(f"plot text cut off: {item.toPlainText()[:40]!r} "
                                f"({box.width():.0f} px, the view shows {visible.width():.0f})")
        for i, first in enumerate(boxes):
            for j in range(i + 1, len(boxes)):
                overlap = first.intersected(boxes[j])
                if overlap.width() > 2 and overlap.height() > 2:
                    problems.append(f"plot texts overlap: {texts[i].toPlainText()[:30]!r} and "
                                    f"{texts[j].toPlainText()[:30]!r}")
    return problems


def tick_label_problems(window: QWidget) -> list[str]:
    """Tick labels drawn over each other, on one axis (pyqtgraph spaces them by the axis'
    length, not by the text's height) or across stacked plots (the end labels of two axes
    one above the other)."""
    import pyqtgraph as pg
    problems = []
    image = QImage(8, 8, QImage.Format.Format_RGB32)
    for view in window.findChildren(pg.GraphicsView):
        if not (view.isVisible() and window.isAncestorOf(view)):
            continue
        labels = []  # (axis, text, its box in the scene)
        for axis in (i for i in view.scene().items() if isinstance(i, pg.AxisItem)
                     and i.isVisible()):
            painter = QPainter(image)
            try:
                specs = axis.generateDrawSpecs(painter)
            finally:
                painter.end()
            labels += [(axis, text, axis.mapRectToScene(QRectF(rect)))
                       for rect, _flags, text in (specs[2] if specs else []) if text]
        for i, (axis, text, box) in enumerate(labels):
            for other_axis, other, other_box in labels[i + 1:]:
                overlap = box.intersected(other_box)
                if overlap.width() > 1 and overlap.height() > 1:
                    where = "one axis" if other_axis is axis else "two axes"
                    problems.append(f"tick labels overlap ({where}): {text!r} and {other!r}")
    return problems


def overlapping_widgets(window: QWidget) -> list[str]:
    """Widgets of one layout drawn over each other (a layout squeezed below what they
    need, e.g. a wrapped label over a plot)."""
    problems = []
    for parent in [window, *window.findChildren(QWidget)]:
        layout = parent.layout()
        if layout is None or not (parent.isVisible() and window.isAncestorOf(parent)
                                  or parent is window):
            continue
        children = [c for c in parent.findChildren(QWidget, options=Qt.FindChildOption.
                                                   FindDirectChildrenOnly)
                    if c.isVisible() and layout.indexOf(c) >= 0]
        for i, first in enumerate(children):
            for other in children[i + 1:]:
                overlap = first.geometry().intersected(other.geometry())
                if overlap.width() > 1 and overlap.height() > 1:
                    problems.append(f"widgets overlap: {_describe(first)} and "
                                    f"{_describe(other)}")
    return problems


def view_text_problems(window: QWidget) -> list[str]:
    """Tree and table headers whose titles are elided, and text and tree views whose lines
    run off the side (a horizontal scroll bar where a reader expects the whole line)."""
    from PySide6.QtWidgets import QAbstractScrollArea, QHeaderView, QPlainTextEdit
    problems = []
    for header in window.findChildren(QHeaderView):
        if not (header.isVisible() and window.isAncestorOf(header)) or \
                header.orientation() != Qt.Orientation.Horizontal:
            continue
        model = header.model()
        for section in range(header.count()):
            if header.isSectionHidden(section):
                continue
            title = str(model.headerData(section, Qt.Orientation.Horizontal) or "")
            if title and header.sectionSize(section) < header.sectionSizeFromContents(
                    section).width() - 1:
                problems.append(f"column title elided: {title!r} ({header.sectionSize(section)}"
                                f" px of {header.sectionSizeFromContents(section).width()})")
    from PySide6.QtWidgets import QTreeView
    for area in window.findChildren(QAbstractScrollArea):
        if isinstance(area, QPlainTextEdit | QTreeView) and area.isVisible() and \
                window.isAncestorOf(area) and area.horizontalScrollBar().maximum() > 0:
            problems.append(f"text runs off the side of a {type(area).__name__} "
                            f"({area.horizontalScrollBar().maximum()} px hidden)")
    return problems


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
    problems += painted_text_problems(window)
    problems += plot_text_problems(window)
    problems += tick_label_problems(window)
    problems += overlapping_widgets(window)
    problems += view_text_problems(window)
    return problems


def settle_layouts() -> None:
    """Lay out what was just shown (a page entered a moment ago still has its widgets at 0
    width: the check would report them all as clipped, a picture would show them so)."""
    from PySide6.QtCore import QCoreApplication, QEvent
    for _ in range(4):  # nested layouts post their requests one level at a time
        QCoreApplication.sendPostedEvents(None, QEvent.Type.LayoutRequest)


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
        settle_layouts()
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
