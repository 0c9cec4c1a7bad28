"""Several units in one session: the set window live, and calibrating a set.

1. Live: the set window with 8 emulated units x 200 Hz (``magcal emulate --units 8`` in
   another process, as hardware would be, or ``--in-process``; each unit on its own pty read by
   pyserial, one reader thread each), all recording, live guidance and method 1 on the worker
   pool, for 60 s (``--quick``: 10 s); ``--mixed``: the units cycle through a lab unit, an
   emulated Xsens MTi and an emulated Shimmer3 (in the app's process: each answers its
   handshake; the MTi sends its field at 100 Hz, the Shimmer3 samples at 204.8 Hz, the
   divider of its 32768 Hz clock nearest 200 Hz). Per unit: frames the unit sent, received, lost
   (sequence gaps, CRC errors, buffer overruns, gaps in the recording file's device clock).
   For the GUI: frames painted per second (the cards' live traces, which redraw on the 30 ms
   display timer), and how late a chained 10 ms timer fires (median, p99, max).
2. Set calibration: 17 recordings (simulated units, one seed each, 60 s at 100 Hz) through
   :func:`magcal.session.calibrate_set` with 2 workers against one recording alone, and the
   command line ``magcal calibrate REC... -o DIR --jobs 2`` (wall time, fresh processes).

Run: ``python benchmarks/bench_unit_set.py [--quick] [--units 8] [--seconds 60]
[--in-process] [--mixed] [--skip-live] [--skip-set] [--method 2]`` (offscreen unless a display
is set).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

if not os.environ.get("DISPLAY"):
    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")

RATE_HZ = 200.0
PROBE_MS = 10
SET_SIZE = 17
SET_METHOD = "2"
MIXED = ("binary-v1", "xsens-mtdata2", "shimmer3")


# -- 1. live -------------------------------------------------------------------------------------
def run_for(seconds: float) -> None:
    from PySide6.QtCore import QEventLoop, QTimer
    loop = QEventLoop()
    QTimer.singleShot(int(seconds * 1000), loop.quit)
    loop.exec()


def wait_until(condition, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise RuntimeError("benchmark setup timed out")
        run_for(0.05)


def lateness_probe(seconds: float) -> np.ndarray:
    """How late chained ``PROBE_MS`` single-shot timers fire while the loop runs ``seconds``."""
    from PySide6.QtCore import QTimer
    late, state = [], {"armed": 0.0}

    def fire():
        late.append((time.perf_counter() - state["armed"]) * 1000 - PROBE_MS)
        arm()

    def arm():
        state["armed"] = time.perf_counter()
        QTimer.singleShot(PROBE_MS, fire)

    arm()
    run_for(seconds)
    return np.array(late)


def emulators_in_a_process(units: int) -> tuple[subprocess.Popen, list[str]]:
    """``magcal emulate --units N`` in its own process (as hardware would be: the app's
    process only reads); its ports, in unit order (SIM-0001...)."""
    process = subprocess.Popen([sys.executable, "-m", "magcal", "emulate", "--units",
                                str(units), "--seed", "1", "--rate", str(RATE_HZ),
                                "--protocol", "binary-v1"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ports = [process.stdout.readline().strip() for _ in range(units)]
    if not all(ports):
        raise RuntimeError("magcal emulate did not start: " + process.stderr.read())
    return process, ports


def sent_frames(process: subprocess.Popen) -> dict[str, int]:
    """Frames each unit sent, from ``magcal emulate``'s summary when it is stopped."""
    import re
    import signal
    process.send_signal(signal.SIGTERM)
    _, err = process.communicate(timeout=30)
    return {m.group(1): int(m.group(2))
            for m in re.finditer(r"magcal emulate: (\S+): sent (\d+) frames", err)}


def file_gaps(path: Path) -> int:
    """Intervals of the recording longer than 1.5 sample periods (device clock, at the rate
    the unit says in the file): frames that are missing from the file."""
    from magcal.recording import load_recording
    recording = load_recording(path)
    rate = float(recording.meta.get("rate_hz") or RATE_HZ)
    return int(np.sum(np.diff(recording.time) > 1.5 / rate))


def bench_live(units: int, seconds: float, in_process: bool, mixed: bool = False) -> None:
    from PySide6.QtCore import QSettings
    from PySide6.QtWidgets import QApplication

    from magcal.recording import load_recording
    from magcal.unit_set import default_members
    app = QApplication.instance() or QApplication([])
    scratch = Path(tempfile.mkdtemp(prefix="bench-unit-set-"))
    os.environ.setdefault("MAGCAL_DATA_DIR", str(scratch / "data"))
    QSettings.setDefaultFormat(QSettings.Format.IniFormat)
    QSettings.setPath(QSettings.Format.IniFormat, QSettings.Scope.UserScope, str(scratch))
    from magcal_studio.unit_set.window import UnitSetWindow
    from magcal_studio.widgets.theme import apply_plot_theme
    apply_plot_theme()
    members = default_members(units)
    process = None
    if not in_process:
        process, ports = emulators_in_a_process(units)
        for member, port in zip(members, ports, strict=True):
            member.port = port
    window = UnitSetWindow(members=members, simulated_rate_hz=RATE_HZ,
                           recordings_root=scratch / "rec")
    if mixed:
        for row in range(units):
            window.setup.table.cellWidget(row, 2).set_protocol(MIXED[row % len(MIXED)])
    window.resize(1280, 800)
    window.show()
    window.setup.athlete.setText("BENCH")
    window.setup.connect_button.click()
    wait_until(lambda: all(u.stats().samples > RATE_HZ for u in window.units))
    window.live.start_button.click()
    wait_until(lambda: all(u.recording and u.session.samples for u in window.units))
    frames0 = [card.trace.frames for card in window.live.cards]
    start = time.perf_counter()
    late = lateness_probe(seconds)
    elapsed = time.perf_counter() - start
    painted = [(card.trace.frames - f0) / elapsed
               for card, f0 in zip(window.live.cards, frames0, strict=True)]
    emulators = {u.member.unit_id: u.acquisition.emulator for u in window.units}
    window.controller.stop_recording()
    stats = {u.member.unit_id: u.stats() for u in window.units}
    window.close()
    sent = ({k: e.stats.sent for k, e in emulators.items()} if in_process
            else sent_frames(process))
    rows = []
    for unit in window.units:
        s, unit_id = stats[unit.member.unit_id], unit.member.unit_id
        rows.append((unit_id, sent.get(unit_id, -1), s.samples,
                     len(load_recording(unit.recording_path)), s.dropped,
                     s.crc_errors + s.malformed, s.overruns, file_gaps(unit.recording_path)))
    where = "in the app's process" if in_process else "in another process (magcal emulate)"
    kinds = ", ".join(f"{u.member.unit_id} {u.protocol}" for u in window.units) if mixed \
        else "binary-v1"
    print(f"\nset window live: {units} emulated units x {RATE_HZ:.0f} Hz ({where}, pty) for "
          f"{seconds:.0f} s, platform {app.platformName()}, {os.cpu_count()} cores, load "
          f"average {os.getloadavg()[0]:.1f}; units: {kinds}")
    print("sent: over the emulator's life (before connecting and after closing too); "
          "received: since connecting; seq gaps: frames sent while connected that never came")
    print(f"{'unit':12s} {'sent':>7s} {'received':>8s} {'in file':>7s} {'seq gaps':>8s} "
          f"{'bad':>4s} {'overrun':>7s} {'file gaps':>9s}")
    for row in rows:
        print(f"{row[0]:12s} {row[1]:7d} {row[2]:8d} {row[3]:7d} {row[4]:8d} {row[5]:4d} "
              f"{row[6]:7d} {row[7]:9d}")
    lost = [r[4] + r[5] + r[6] + r[7] for r in rows]
    print(f"frames lost per unit (seq gaps + bad + overruns + gaps in the file): "
          f"{' '.join(map(str, lost))}")
    print(f"GUI frames painted per second (per card trace): min {min(painted):.1f}, median "
          f"{np.median(painted):.1f} (target >= 20)")
    print(f"event-loop lateness of a {PROBE_MS} ms timer: median {np.median(late):.2f} ms, "
          f"p99 {np.percentile(late, 99):.2f} ms, max {late.max():.2f} ms ({len(late)} probes)")


# -- 2. calibrating a set ---------------------------------------------------------------------
def make_recordings(folder: Path, count: int) -> list[Path]:
    from magcal.device.emulator import unit_config
    from magcal.simulate import Simulator
    paths = []
    for seed in range(1, count + 1):
        config = unit_config(seed).with_overrides(rate_hz=100.0, duration_s=60.0)
        recording = Simulator(config, seed).recording()
        paths.append(recording.save(folder / f"SIM-{seed:04d}.csv"))
    return paths


def bench_set(count: int, workers: int, method: str = SET_METHOD) -> None:
    from magcal.session import UnitJob, calibrate_set
    scratch = Path(tempfile.mkdtemp(prefix="bench-set-"))
    paths = make_recordings(scratch, count)

    def jobs(paths, out):
        out.mkdir(exist_ok=True)
        return [UnitJob(p, out / f"{p.stem}.json", method) for p in paths]

    calibrate_set(jobs(paths[:1], scratch / "warm"), scratch / "warm" / "set.json")  # numba
    rows = []
    for label, subset, n_workers in (("1 recording", paths[:1], 1),
                                     (f"{count} recordings, 1 worker", paths, 1),
                                     (f"{count} recordings, {workers} workers", paths, workers)):
        out = scratch / label.replace(" ", "_").replace(",", "")
        started = time.perf_counter()
        doc = calibrate_set(jobs(subset, out), out / "set.json", workers=n_workers)
        wall = time.perf_counter() - started
        done = sum(1 for e in doc["profiles"] if e["profile"])
        rows.append((f"calibrate_set, {label}", wall, done, len(subset)))
    for label, subset in (("1 recording", paths[:1]), (f"{count} recordings", paths)):
        out = scratch / ("cli_" + str(len(subset)))
        command = [sys.executable, "-m", "magcal", "calibrate", *map(str, subset), "--method",
                   method, "-o", str(out if len(subset) > 1 else out.with_suffix(".json"))]
        if len(subset) > 1:
            command += ["--jobs", str(workers)]
        started = time.perf_counter()
        finished = subprocess.run(command, capture_output=True, text=True)
        wall = time.perf_counter() - started
        rows.append((f"magcal calibrate, {label}" + (f" --jobs {workers}" if len(subset) > 1
                                                     else ""), wall,
                     finished.returncode, len(subset)))
    print(f"\ncalibrating a set: method {method}, simulated units (one seed each), 60 s at "
          f"100 Hz, {os.cpu_count()} cores")
    print(f"{'run':50s} {'wall s':>7s} {'per unit s':>10s} {'result':>8s}")
    for name, wall, result, n in rows:
        outcome = f"{result}/{n}" if name.startswith("calibrate_set") else f"exit {result}"
        print(f"{name:50s} {wall:7.2f} {wall / n:10.2f} {outcome:>8s}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="10 s live instead of 60 s")
    parser.add_argument("--seconds", type=float, help="live duration (default 60, quick 10)")
    parser.add_argument("--units", type=int, default=8)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--skip-live", action="store_true")
    parser.add_argument("--skip-set", action="store_true")
    parser.add_argument("--in-process", action="store_true",
                        help="run the emulated units in the app's process (they then share its "
                        "interpreter; default: magcal emulate in another process)")
    parser.add_argument("--mixed", action="store_true",
                        help="units of mixed protocols: lab unit, Xsens MTi, Shimmer3 (in the "
                        "app's process)")
    parser.add_argument("--method", default=SET_METHOD, help="method of the set calibration")
    args = parser.parse_args()
    seconds = args.seconds or (10.0 if args.quick else 60.0)
    if not args.skip_live:
        bench_live(args.units, seconds, args.in_process or args.mixed, args.mixed)
    if not args.skip_set:
        bench_set(SET_SIZE, args.workers, args.method)


if __name__ == "__main__":
    main()
