"""Start-up as a user meets it: wall times of fresh ``magcal`` processes (medians), the compute
``magcal calibrate`` reports, the first calibration after an install (numba's cache empty),
and where the time of a warm ``calibrate`` goes (imports, numba's start, kernel loads, filter).

    python benchmarks/bench_startup.py [--runs 5] [--fresh-runs 1]

Recording: the simulator's calibration motion, 60 s at 100 Hz (6000 samples). "warm" runs use
numba's normal cache (filled by a first run here); "fresh install" points NUMBA_CACHE_DIR at
an empty folder, as after installing. The machine's load shows in the spread (min-max).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

COMPUTE = re.compile(r"samples in ([0-9.]+) s")
TARGETS = {"--version": 0.25, "--help": 0.25, "calibrate 2": 1.0, "compute 2": 0.10,
           "compute refined": 0.5, "fresh 2": 8.0}

PROBE = r"""
import json, sys, time
t0 = time.perf_counter()
import numpy, scipy.linalg, numba
from magcal.session import Session  # what `magcal calibrate` imports
from magcal.recording import load_recording
from magcal.calibration import calibrate
t1 = time.perf_counter()
recording = load_recording(sys.argv[1])
t2 = time.perf_counter()
from numba.core.registry import cpu_target
cpu_target.target_context.refresh()  # numba's one-off start in a process (typing, registries)
t3 = time.perf_counter()
calibrate(recording, sys.argv[2])
t4 = time.perf_counter()
calibrate(recording, sys.argv[2])
t5 = time.perf_counter()
from magcal.calibration import _ekf_kernel, _refined_kernel
kernels = {}
for module in (_ekf_kernel, _refined_kernel):
    for name in dir(module):
        f = getattr(module, name)
        if hasattr(f, "signatures") and getattr(f, "py_func", None) and \
                f.py_func.__module__ == module.__name__:
            kernels[f"{module.__name__.rsplit('.', 1)[1]}.{name}"] = {
                "signatures": len(f.signatures), "cache_hits": sum(f.stats.cache_hits.values()),
                "cache_misses": sum(f.stats.cache_misses.values())}
print(json.dumps({"imports": t1 - t0, "load_recording": t2 - t1, "numba_start": t3 - t2,
                  "first_call": t4 - t3, "warm_call": t5 - t4, "kernels": kernels}))
"""


#: The installed ``magcal`` script beside this interpreter, as a user types it.
SCRIPT = Path(sys.executable).with_name("magcal")
COMMAND = [str(SCRIPT)] if SCRIPT.exists() else [sys.executable, "-m", "magcal"]


def magcal(*args, env=None) -> tuple[float, subprocess.CompletedProcess]:
    started = time.perf_counter()
    done = subprocess.run([*COMMAND, *map(str, args)], env=env, capture_output=True, text=True)
    wall = time.perf_counter() - started
    if done.returncode != 0:
        raise SystemExit(f"magcal {' '.join(map(str, args))} failed:\n{done.stderr}")
    return wall, done


def compute_s(done: subprocess.CompletedProcess) -> float:
    return float(COMPUTE.search(done.stdout).group(1))


def summary(values: list[float]) -> str:
    return (f"{statistics.median(values):7.3f} s  ({min(values):.3f}-{max(values):.3f}, "
            f"n={len(values)})")


def row(name: str, values: list[float], target_key: str | None = None) -> None:
    target = TARGETS.get(target_key or name)
    verdict = "" if target is None else (
        f"target {target:g} s: {'met' if statistics.median(values) <= target else 'MISSED'}")
    print(f"  {name:<44}{summary(values)}  {verdict}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--fresh-runs", type=int, default=1)
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="bench-startup-"))
    recording = work / "rec.csv"
    magcal("simulate", recording, "--duration", 60, "--rate", 100, "--seed", 1)
    for method in ("2", "refined"):  # fill numba's cache, so that the runs below are warm
        magcal("calibrate", recording, "--method", method, "-o", work / "warm.json")

    print(f"magcal start-up, {sys.platform}, {os.cpu_count()} cores, load average "
          f"{os.getloadavg()[0]:.1f}; recording 6000 samples (60 s at 100 Hz)")
    print("Fresh processes, warm numba cache (median, min-max):")
    for flag in ("--version", "--help"):
        row(f"magcal {flag}", [magcal(flag)[0] for _ in range(args.runs)], flag)
    for method in ("2", "refined"):
        runs = [magcal("calibrate", recording, "--method", method, "-o", work / "p.json")
                for _ in range(args.runs)]
        row(f"magcal calibrate --method {method} (whole)", [w for w, _ in runs],
            f"calibrate {method}")
        row(f"  compute it reports ({method})", [compute_s(d) for _, d in runs],
            f"compute {method}")

    print("First calibration after an install (NUMBA_CACHE_DIR empty):")
    for method in ("2", "refined"):
        walls, noticed = [], []
        for _ in range(args.fresh_runs):
            env = {**os.environ, "NUMBA_CACHE_DIR": tempfile.mkdtemp(dir=work)}
            wall, done = magcal("calibrate", recording, "--method", method, "-o",
                                work / "p.json", env=env)
            walls.append(wall)
            noticed.append("compiling the filter kernels" in done.stderr)
        row(f"magcal calibrate --method {method}, fresh", walls, f"fresh {method}")
        print(f"  {'':44}compile notice on stderr: {all(noticed)}")

    print("Where a warm calibrate's time goes (one fresh process each, in-process timers):")
    for method in ("2", "refined"):
        probe = subprocess.run([sys.executable, "-c", PROBE, str(recording), method],
                               capture_output=True, text=True, check=True)
        info = json.loads(probe.stdout)
        print(f"  method {method}: imports {info['imports']:.3f} s, load recording "
              f"{info['load_recording']:.3f} s, numba start {info['numba_start']:.3f} s, "
              f"first calibrate {info['first_call']:.3f} s (kernel loads included), "
              f"warm calibrate {info['warm_call']:.3f} s")
        used = {k: v for k, v in info["kernels"].items() if v["signatures"]}
        print("    kernels used: " + ", ".join(
            f"{k} ({v['signatures']} sig, cache hits {v['cache_hits']}, misses "
            f"{v['cache_misses']})" for k, v in used.items()))
        unused = sorted(set(info["kernels"]) - set(used))
        print(f"    not loaded: {', '.join(unused) or '-'}")


if __name__ == "__main__":
    main()
