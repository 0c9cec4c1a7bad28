"""A study's archive at scale: ``magcal batch`` on a synthetic study.

The study: SESSIONS sessions x UNITS units, each unit a 60 s calibration recording at 100 Hz
(simulated, its own seed, 1 of 40 units resting so that it is refused) and TRIALS trials of
20 s per session (one recording per unit). Each configuration runs ``magcal batch`` as a fresh
process into a new output folder: on 1, 2 and all local cores (``--jobs``) and on a local Dask
cluster of worker processes (``--scheduler``; the cluster is started here, its workers are
not counted in the peak memory). Printed per configuration: wall time, calibrated units per
second, seconds per session, peak memory of the largest process (the batch process or one of
its local workers; ru_maxrss), then a rerun that finds everything up to date, and how the time
grows with the study's size (1/4, 1/2, all of the sessions, on all cores).

Run: ``python benchmarks/bench_batch.py [--sessions 12] [--units 8] [--trials 1]
[--method 2] [--skip-dask] [--keep DIR]``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from magcal.simulate import SimulationConfig, simulate

SEGMENTS = ("pelvis", "femur_r", "femur_l", "tibia_r", "tibia_l", "calcn_r", "calcn_l", "torso")


def make_study(root: Path, sessions: int, units: int, trials: int) -> int:
    """Write the study; the number of calibration recordings."""
    count = 0
    for s in range(sessions):
        for u in range(units):
            seed = 1000 * s + u
            unit, segment = f"U{u:02d}", SEGMENTS[u % len(SEGMENTS)]
            motion = "static" if (count % 40) == 39 else "calibration"
            rec, _ = simulate(SimulationConfig(duration_s=60.0, rate_hz=100.0, motion=motion),
                              seed=seed)
            rec.meta.update(unit_id=unit, segment=segment if u < len(SEGMENTS) else unit)
            _save(rec, root / f"S{s:03d}" / "calibration" / f"{unit}.csv")
            count += 1
            for t in range(trials):
                trial, _ = simulate(SimulationConfig(duration_s=20.0, rate_hz=100.0,
                                                     motion="validation"), seed=seed + 500 + t)
                trial.meta.update(rec.meta)
                _save(trial, root / f"S{s:03d}" / "trials" / f"T{t}" / f"{unit}.csv")
    return count


def _save(recording, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    recording.save(path)


#: Runs ``magcal batch`` in a process of its own and prints the largest descendant's peak RSS
#: (kB), so that each configuration's peak is its own.
PEAK_WRAPPER = ("import resource, subprocess, sys; "
                "code = subprocess.call([sys.executable, '-m', 'magcal', 'batch', *sys.argv[1:]]); "
                "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, file=sys.stderr); "
                "sys.exit(code)")


def run(args: list[str]) -> tuple[float, float, str]:
    """Wall seconds, peak MB of the largest process, last output line of ``magcal batch``."""
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", PEAK_WRAPPER, *args], capture_output=True,
                          text=True)
    wall = time.perf_counter() - start
    if done.returncode not in (0, 3):
        raise SystemExit(f"magcal batch failed ({done.returncode}): {done.stderr[-2000:]}")
    peak_mb = int(done.stderr.strip().splitlines()[-1]) / 1024
    return wall, peak_mb, done.stdout.strip().splitlines()[-1]


def study_subset(root: Path, sessions: int, into: Path) -> Path:
    into.mkdir()
    for folder in sorted(root.iterdir())[:sessions]:
        os.symlink(folder, into / folder.name)
    return into


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sessions", type=int, default=12)
    p.add_argument("--units", type=int, default=8)
    p.add_argument("--trials", type=int, default=1)
    p.add_argument("--method", default="2")
    p.add_argument("--skip-dask", action="store_true")
    p.add_argument("--keep", type=Path, help="keep the study and outputs in this folder")
    a = p.parse_args()
    work = a.keep or Path(tempfile.mkdtemp(prefix="magcal-bench-batch-"))
    study = work / "study"
    t0 = time.perf_counter()
    units = make_study(study, a.sessions, a.units, a.trials)
    print(f"study: {a.sessions} sessions x {a.units} units (60 s at 100 Hz) + {a.trials} "
          f"trial(s) of 20 s per session = {units} calibrations, "
          f"{a.sessions * a.trials} trials; generated in {time.perf_counter() - t0:.0f} s; "
          f"method {a.method}; {os.cpu_count()} cores")
    cores = os.cpu_count() or 1
    configs = [("1 core", ["--jobs", "1"]), ("2 cores", ["--jobs", "2"])]
    if cores > 2:
        configs.append((f"{cores} cores", ["--jobs", str(cores)]))
    print("\n| where | wall (s) | units/s | s/session | peak MB (largest process) |")
    print("|---|---|---|---|---|")
    rows = []
    for label, extra in configs:
        out = work / f"out-{label.replace(' ', '')}"
        wall, peak, _ = run([str(study), "-o", str(out), "--method", a.method, *extra])
        rows.append((label, wall, peak))
    if not a.skip_dask:
        from distributed import LocalCluster

        with LocalCluster(n_workers=min(2, cores), threads_per_worker=1, processes=True,
                          dashboard_address=None) as cluster:
            out = work / "out-dask"
            wall, peak, _ = run([str(study), "-o", str(out), "--method", a.method,
                                 "--scheduler", cluster.scheduler_address])
            rows.append((f"Dask LocalCluster, {min(2, cores)} workers", wall, float("nan")))
    for label, wall, peak in rows:
        peak_text = f"{peak:.0f}" if peak == peak else "n/a (workers outside)"
        print(f"| {label} | {wall:.1f} | {units / wall:.2f} | {wall / a.sessions:.2f} | "
              f"{peak_text} |")

    rerun, _, line = run([str(study), "-o", str(work / "out-2cores"), "--jobs", "2",
                          "--method", a.method])
    print(f"\nrerun (2 cores, nothing changed): {rerun:.1f} s ({line})")

    print("\n| sessions | calibrations | wall (s), all cores | s/session |")
    print("|---|---|---|---|")
    for n in sorted({max(1, a.sessions // 4), max(1, a.sessions // 2), a.sessions}):
        subset = study_subset(study, n, work / f"subset-{n}") if n < a.sessions else study
        wall, _, _ = run([str(subset), "-o", str(work / f"grow-{n}"), "--jobs", str(cores),
                          "--method", a.method])
        print(f"| {n} | {n * a.units} | {wall:.1f} | {wall / n:.2f} |")
    best = min(wall for _, wall, _ in rows)
    per_unit = best / units
    print(f"\nat the best rate measured ({1 / per_unit:.2f} units/s), 20,000 calibrations (and "
          f"their trials at this study's ratio) take about {20000 * per_unit / 3600:.1f} h "
          f"here; on a cluster the time divides by the number of workers.")


if __name__ == "__main__":
    main()
