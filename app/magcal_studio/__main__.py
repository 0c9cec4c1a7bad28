"""``magcal-studio``: the desktop application.

``--simulated`` uses the built-in simulated sensor unit (an emulated unit on a real
pseudo-terminal) even when a port is plugged in; ``--self-test`` opens the main window on it,
checks that samples arrive and plots redraw, and exits 0 (for packaging smoke tests).
"""

from __future__ import annotations

import argparse
import sys

SELF_TEST_TIMEOUT_MS = 20000
SELF_TEST_SAMPLES = 200


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    import magcal
    parser = argparse.ArgumentParser(prog="magcal-studio", description=__doc__.splitlines()[0])
    parser.add_argument("--simulated", action="store_true",
                        help="use the built-in simulated sensor unit")
    parser.add_argument("--self-test", action="store_true",
                        help="open on the simulated unit, check data flow, exit 0 on success")
    parser.add_argument("--time-scale", type=float, default=1.0, metavar="K",
                        help="simulated unit only: run its motion K times faster (demos)")
    parser.add_argument("--units", type=int, metavar="N",
                        help="open the set window with N units (several units in one session)")
    parser.add_argument("--version", action="version", version=f"magcal {magcal.__version__}")
    return parser.parse_args(argv)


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


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    from PySide6.QtCore import QCoreApplication, Qt
    from PySide6.QtGui import QIcon
    from PySide6.QtWidgets import QApplication

    from magcal.resources import resource_path

    from .main_window import MainWindow
    from .settings import APPLICATION, ORGANISATION
    from .widgets.theme import apply_plot_theme
    # pyqtgraph caches its GL shader programs: every GL view must share one context group.
    QCoreApplication.setAttribute(Qt.ApplicationAttribute.AA_ShareOpenGLContexts)
    app = QApplication.instance() or QApplication(sys.argv[:1])
    app.setOrganizationName(ORGANISATION)
    app.setApplicationName(APPLICATION)
    app.setDesktopFileName("magcal-studio")  # matches packaging/magcal-studio.desktop
    app.setWindowIcon(QIcon(str(resource_path("icons", "magcal.svg"))))
    apply_plot_theme()
    if args.units:
        from .unit_set.window import UnitSetWindow
        window = UnitSetWindow(max(1, args.units), time_scale=args.time_scale)
        window.show()
        return app.exec()
    window = MainWindow(time_scale=args.time_scale, simulated=args.simulated or args.self_test)
    window.show()
    if args.self_test:
        return self_test(window, app)
    return app.exec()


if __name__ == "__main__":
    sys.exit(main())
