"""``magcal-studio``: the desktop application.

``--simulated`` uses the built-in simulated sensor unit (an emulated unit on a real
pseudo-terminal) even when a port is plugged in; ``--self-test`` opens the main window on it,
checks that samples arrive and plots redraw, and exits 0 (for packaging smoke tests), with a
temporary library and settings (the user's are never touched); with ``--screenshots DIR`` it
drives the whole wizard instead and saves one picture per page and results tab.
``--report OUT.pdf --recording CAL.csv [--validate VAL.csv]`` writes the session report
without a window, ``--report OUT.pdf --set SET.json [--validate TRIAL.csv ...]`` the set
report of an exported set. Without a display the headless modes run offscreen; the
window itself says that there is no display instead of aborting.
"""

from __future__ import annotations

import argparse
import ctypes.util
import os
import sys

SELF_TEST_TIMEOUT_MS = 20000
SELF_TEST_SAMPLES = 200


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    import magcal
    parser = argparse.ArgumentParser(prog="magcal-studio", description=__doc__.splitlines()[0])
    parser.add_argument("--simulated", action="store_true",
                        help="use the built-in simulated sensor unit")
    parser.add_argument("--self-test", action="store_true",
                        help="open on the simulated unit, check data flow, exit 0 on success "
                        "(with a temporary library and settings: nothing of yours is touched)")
    parser.add_argument("--time-scale", type=float, default=1.0, metavar="K",
                        help="simulated unit only: run its motion K times faster (demos)")
    parser.add_argument("--screenshots", metavar="DIR",
                        help="with --self-test: drive the whole wizard, save a PNG per page")
    parser.add_argument("--theme", choices=("system", "light", "dark", "both"),
                        default="system", help="colour theme (both: screenshots of each, in "
                        "DIR/light and DIR/dark)")
    parser.add_argument("--window-size", default="1280x800", metavar="WxH",
                        help="window size for --screenshots (default 1280x800)")
    parser.add_argument("--report", metavar="OUT.pdf",
                        help="write the session report of --recording, without a window")
    parser.add_argument("--recording", metavar="CAL.csv", help="with --report: the recording")
    parser.add_argument("--set", metavar="SET.json",
                        help="with --report: the set report of an exported set.json")
    parser.add_argument("--validate", metavar="VAL.csv", nargs="+", default=[],
                        help="with --report: a validation recording (Table 2, Figs. 3-5); "
                        "with --set: trial recordings, each scored with its unit")
    parser.add_argument("--units", type=int, metavar="N",
                        help="open the set window with N units (several units in one session)")
    parser.add_argument("--version", action="version", version=f"magcal {magcal.__version__}")
    args = parser.parse_args(argv)
    if args.report and bool(args.recording) == bool(args.set):
        parser.error("--report needs --recording CAL.csv or --set SET.json")
    if args.recording and len(args.validate) > 1:
        parser.error("--report --recording takes one --validate recording")
    if args.screenshots and not args.self_test:
        parser.error("--screenshots goes with --self-test")
    return args


# Qt's xcb platform plugin loads these; without them Qt aborts (and blames xcb-cursor0).
XCB_LIBRARIES = ("xcb-cursor", "xcb-icccm", "xcb-keysyms", "xkbcommon-x11", "xcb-xkb",
                 "xcb-render-util", "xcb-image", "xcb-randr", "xcb-shape")
XCB_PACKAGES = ("libxcb-cursor0 libxcb-icccm4 libxcb-keysyms1 libxkbcommon-x11-0 libxcb-xkb1 "
                "libxcb-render-util0 libxcb-image0 libxcb-randr0 libxcb-shape0")


def display_problem() -> str:
    """'' when Qt can open a window here, else why not (Linux/X11 only; elsewhere '')."""
    if not sys.platform.startswith("linux") or os.environ.get("QT_QPA_PLATFORM"):
        return ""
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return "no display (DISPLAY and WAYLAND_DISPLAY are not set)"
    if os.environ.get("WAYLAND_DISPLAY") and not os.environ.get("DISPLAY"):
        return ""
    missing = [name for name in XCB_LIBRARIES if ctypes.util.find_library(name) is None]
    if missing:
        return (f"the X11 libraries Qt needs are missing ({', '.join(missing)}): install "
                f"them, on Debian/Ubuntu: apt-get install {XCB_PACKAGES}")
    if not x_server_answers(os.environ["DISPLAY"]):
        return f"no X server answers on DISPLAY={os.environ['DISPLAY']}"
    return ""


def x_server_answers(display: str) -> bool:
    """Whether an X connection to ``display`` opens (Qt aborts when it does not)."""
    library = ctypes.util.find_library("xcb")
    if library is None:
        return True  # nothing to ask with: let Qt try
    xcb = ctypes.CDLL(library)
    xcb.xcb_connect.restype = ctypes.c_void_p
    xcb.xcb_connect.argtypes = [ctypes.c_char_p, ctypes.c_void_p]
    xcb.xcb_connection_has_error.argtypes = [ctypes.c_void_p]
    xcb.xcb_disconnect.argtypes = [ctypes.c_void_p]
    connection = xcb.xcb_connect(display.encode(), None)
    try:
        return xcb.xcb_connection_has_error(connection) == 0
    finally:
        xcb.xcb_disconnect(connection)


def choose_platform(args) -> str:
    """Headless modes fall back to the offscreen platform; the window cannot: its message."""
    problem = display_problem()
    if not problem:
        return ""
    if args.report or args.self_test:
        os.environ["QT_QPA_PLATFORM"] = "offscreen"
        if args.self_test:
            print(f"magcal-studio: {problem}: running offscreen", file=sys.stderr)
        return ""
    return (f"magcal-studio: cannot open a window: {problem}. Run it in a desktop session, "
            "or use --self-test or --report, which run without a display.")


def self_test(window, app) -> int:
    """Exit status 0 when the simulated unit streams and the plots redraw in time."""
    from PySide6.QtCore import QElapsedTimer, QTimer
    clock = QElapsedTimer()
    clock.start()
    status = {"code": 1}

    def check():
        plots = window.connect_page.plots
        if window.context.unit.stats().samples >= SELF_TEST_SAMPLES and plots.redraws >= 5:
            print(f"self-test ok: {window.context.unit.stats().samples} samples, "
                  f"{plots.redraws} redraws")
            status["code"] = 0
            window.close()
        elif clock.elapsed() > SELF_TEST_TIMEOUT_MS:
            print("self-test failed: no data from the simulated unit", file=sys.stderr)
            window.close()
        else:
            QTimer.singleShot(100, check)

    QTimer.singleShot(100, check)
    app.exec()
    return status["code"]


def run_report(args) -> int:
    """The session report (exit 3 when no profile could be written: the report says why) or
    the set report, without a window; bad input is one line and exit 2."""
    from magcal.errors import CalibrationRefused, InputError

    from .report import check_report_path, headless_report
    from .unit_set.report import headless_set_report
    try:
        check_report_path(args.report)  # a missing folder is said at once, before computing
        if args.set:
            print(f"report written: {headless_set_report(args.report, args.set, args.validate)}")
            return 0
        path, profiles = headless_report(args.report, args.recording,
                                         (args.validate or [None])[0])
    except (InputError, CalibrationRefused) as exc:
        print(f"magcal-studio: {exc}", file=sys.stderr)
        return 2
    print(f"report written: {path}")
    if not profiles:
        print("magcal-studio: no profile written: the calibration was refused or failed its "
              "quality checks; the report's summary says why", file=sys.stderr)
        return 3
    return 0


def run_screenshots(args, app, make_window) -> int:
    from .screenshots import ScreenshotDrive
    from .widgets.theme import apply_theme
    width, height = (int(v) for v in args.window_size.lower().split("x"))
    themes = ("light", "dark") if args.theme == "both" else (args.theme,)
    status = 0
    for theme in themes:
        if theme != "system":
            apply_theme(app, theme)
        window = make_window()
        window.resize(width, height)
        window.show()
        directory = args.screenshots if len(themes) == 1 else os.path.join(args.screenshots,
                                                                           theme)
        codes = []

        def done(code, window=window, codes=codes):
            codes.append(code)
            window.close()
            app.quit()

        drive = ScreenshotDrive(window, directory, width, done)
        drive.start()
        app.exec()
        status = max(status, codes[0] if codes else 1)
    return status


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    refusal = choose_platform(args)
    if refusal:
        print(refusal, file=sys.stderr)
        return 2
    if not args.self_test:
        return run(args)
    import tempfile

    from .settings import isolate
    # A test, not a session: its profiles, recordings and window geometry go to a folder of
    # its own, removed at the end; the lab's library and remembered layout stay as they were.
    with tempfile.TemporaryDirectory(prefix="magcal-self-test-") as folder:
        isolate(folder)
        return run(args)


def run(args) -> int:
    from PySide6.QtCore import QCoreApplication, Qt
    from PySide6.QtGui import QIcon
    from PySide6.QtWidgets import QApplication

    from magcal.resources import resource_path

    from .main_window import MainWindow
    from .settings import APPLICATION, ORGANISATION
    from .widgets.theme import apply_plot_theme, apply_theme
    # pyqtgraph caches its GL shader programs: every GL view must share one context group.
    QCoreApplication.setAttribute(Qt.ApplicationAttribute.AA_ShareOpenGLContexts)
    app = QApplication.instance() or QApplication(sys.argv[:1])
    app.setOrganizationName(ORGANISATION)
    app.setApplicationName(APPLICATION)
    app.setDesktopFileName("magcal-studio")  # matches packaging/magcal-studio.desktop
    app.setWindowIcon(QIcon(str(resource_path("icons", "magcal.svg"))))
    apply_plot_theme()
    if args.report:
        return run_report(args)
    if args.theme in ("light", "dark") and not args.screenshots:
        apply_theme(app, args.theme)
    make_window = lambda: MainWindow(  # noqa: E731
        time_scale=args.time_scale, simulated=args.simulated or args.self_test)
    if args.screenshots:
        return run_screenshots(args, app, make_window)
    if args.units:
        from .unit_set.window import UnitSetWindow
        window = UnitSetWindow(max(1, args.units), time_scale=args.time_scale)
        window.show()
        return app.exec()
    window = make_window()
    window.show()
    if args.self_test:
        return self_test(window, app)
    return app.exec()


if __name__ == "__main__":
    sys.exit(main())
