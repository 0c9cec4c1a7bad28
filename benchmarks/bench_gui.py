"""GUI responsiveness with the simulated unit streaming at 200 Hz (real pty + pyserial).

Measures, for the Connect page (live plots) and the Motion page (live guidance every 0.5 s,
method 1 re-run every 2 s on workers):

- redraw rate: frames the live-plot viewport actually painted per second;
- event-loop latency: how late a 10 ms single-shot timer fires (median, p99, max).

Run: ``python benchmarks/bench_gui.py [--seconds 10]`` (offscreen unless a display is set).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import numpy as np

if not os.environ.get("DISPLAY"):
    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
os.environ.setdefault("MAGCAL_STUDIO_DATA", tempfile.mkdtemp(prefix="bench-gui-"))

from PySide6.QtCore import QEventLoop, QSettings, QTimer  # noqa: E402
from PySide6.QtWidgets import QApplication  # noqa: E402

RATE_HZ = 200.0
PROBE_MS = 10


def run_for(seconds: float) -> None:
    loop = QEventLoop()
    QTimer.singleShot(int(seconds * 1000), loop.quit)
    loop.exec()


def wait_until(condition, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise RuntimeError("benchmark setup timed out")
        run_for(0.05)


def measure(window, seconds: float, counter) -> dict:
    """Paint rate of ``counter`` and lateness of chained 10 ms timers over ``seconds``."""
    lateness, state = [], {"armed": 0.0}

    def fire():
        lateness.append((time.perf_counter() - state["armed"]) * 1000 - PROBE_MS)
        arm()

    def arm():
        state["armed"] = time.perf_counter()
        QTimer.singleShot(PROBE_MS, fire)

    frames0, start = counter.frames, time.perf_counter()
    arm()
    run_for(seconds)
    elapsed = time.perf_counter() - start
    late = np.array(lateness)
    return {"painted_fps": (counter.frames - frames0) / elapsed,
            "samples_hz": window.context.unit.stats().rate_hz,
            "median_ms": float(np.median(late)), "p99_ms": float(np.percentile(late, 99)),
            "max_ms": float(late.max()), "probes": len(late)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    args = parser.parse_args()
    app = QApplication([])
    QSettings.setDefaultFormat(QSettings.Format.IniFormat)
    QSettings.setPath(QSettings.Format.IniFormat, QSettings.Scope.UserScope,
                      os.environ["MAGCAL_STUDIO_DATA"])
    from magcal_studio.main_window import MainWindow
    from magcal_studio.widgets.theme import apply_plot_theme
    apply_plot_theme()
    window = MainWindow(simulated=True, simulated_rate_hz=RATE_HZ)
    window.resize(1280, 860)
    window.show()
    wait_until(lambda: window.context.unit.stats().samples > RATE_HZ
               and window.engine.state == "ok")
    rows = {"connect page, live plots": measure(window, args.seconds,
                                                window.connect_page.plots.painted)}
    window.next_button.click()
    window.session_page.athlete.setText("BENCH")
    window.next_button.click()
    wait_until(lambda: window.stack.currentWidget() is window.motion_page)
    motion_paint = _ViewportCounter(window.motion_page.coverage)
    rows["motion page, live guidance + method 1"] = measure(window, args.seconds, motion_paint)
    window.close()
    print(f"magcal studio, simulated unit at {RATE_HZ:.0f} Hz, {args.seconds:.0f} s per row, "
          f"platform {app.platformName()}")
    print(f"{'scenario':40s} {'painted/s':>9s} {'samples/s':>9s} {'late med':>9s} "
          f"{'p99':>7s} {'max':>7s} (ms, {PROBE_MS} ms timer)")
    for name, r in rows.items():
        print(f"{name:40s} {r['painted_fps']:9.1f} {r['samples_hz']:9.1f} {r['median_ms']:9.2f} "
              f"{r['p99_ms']:7.2f} {r['max_ms']:7.2f}")


class _ViewportCounter:
    """Paint events of a widget (the motion page redraws its coverage view per guidance)."""

    def __init__(self, widget):
        from magcal_studio.widgets.live_plots import _PaintCounter
        self._counter = _PaintCounter(widget)
        widget.installEventFilter(self._counter)

    @property
    def frames(self) -> int:
        return self._counter.frames


if __name__ == "__main__":
    main()
