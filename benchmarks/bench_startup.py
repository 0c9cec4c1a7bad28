"""Start-up as a user meets it: wall times of fresh ``magcal`` processes (medians), the compute
``magcal calibrate`` reports, the first calibration after an install (numba's cache empty),
which kernels ran (ahead-of-time module or numba's JIT), the time the ahead-of-time build adds
to an install, and where the time of a warm ``calibrate`` goes (imports, numba's start when
the JIT runs, kernel loads, the methods).

    python benchmarks/bench_startup.py [--runs 5] [--fresh-runs 1] [--fresh-venv]

Recording: the simulator's calibration motion, 60 s at 100 Hz (6000 samples). "warm" runs use
numba's normal cache (filled by a first run here) when the JIT runs; "fresh install" points
NUMBA_CACHE_DIR at an empty folder, as after installing, once with the ahead-of-time kernels
(as installed) and once without them (``MAGCAL_KERNELS=jit``: no compiler at install).
``--fresh-venv`` also clones this checkout, makes a new venv, ``pip install -e ".[test]"``
(the build hook compiling the kernels) and runs the first calibration with that venv's
``magcal``. The machine's load shows in the spread (min-max).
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
           "compute refined": 0.5, "fresh 2": 8.0, "fresh refined": 8.0}
ROOT = Path(__file__).resolve().parents[1]

PROBE = r"""
import json, sys, time
t0 = time.perf_counter()
import numpy, scipy.linalg
from magcal.session import Session  # what `magcal calibrate` imports
from magcal.recording import load_recording
from magcal.calibration import calibrate
from magcal import _jit
t1 = time.perf_counter()
recording = load_recording(sys.argv[1])
t2 = time.perf_counter()
if _jit.backend() == "jit":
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
        if getattr(f, "py_func", None) is None or f.py_func.__module__ != module.__name__:
            continue
        key = f"{module.__name__.rsplit('.', 1)[1]}.{name}"
        if hasattr(f, "signatures"):  # a numba dispatcher
            kernels[key] = {"signatures": len(f.signatures),
                            "cache_hits": sum(f.stats.cache_hits.values()),
                            "cache_misses": sum(f.stats.cache_misses.values())}
        elif isinstance(f, _jit.AotKernel):
            kernels[key] = {"aot": True}
print(json.dumps({"imports": t1 - t0, "load_recording": t2 - t1, "numba_start": t3 - t2,
                  "first_call": t4 - t3, "warm_call": t5 - t4, "kernels": kernels,
                  "backend": _jit.backend(), "why": _jit.aot_reason(),
                  "numba_imported": "numba" in sys.modules}))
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
    target = TARGETS.get(name if target_key is None else target_key)
    verdict = "" if target is None else (
        f"target {target:g} s: {'met' if statistics.median(values) <= target else 'MISSED'}")
    print(f"  {name:<44}{summary(values)}  {verdict}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--fresh-runs", type=int, default=1)
    parser.add_argument("--fresh-venv", action="store_true",
                        help="also: clone, new venv, pip install -e .[test], first calibration")
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="bench-startup-"))
    recording = work / "rec.csv"
    magcal("simulate", recording, "--duration", 60, "--rate", 100, "--seed", 1)
    for method in ("2", "refined"):  # fill numba's cache (JIT), so that the runs below are warm
        magcal("calibrate", recording, "--method", method, "-o", work / "warm.json")

    print(f"magcal start-up, {sys.platform}, {os.cpu_count()} cores, load average "
          f"{os.getloadavg()[0]:.1f}; recording 6000 samples (60 s at 100 Hz)")
    print(f"Kernels: {kernel_backend()}")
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

    fresh_install(recording, work, args.fresh_runs)
    aot_build_time(work)
    if args.fresh_venv:
        fresh_venv(recording, work)
    where_time_goes(recording)


def kernel_backend(env=None) -> str:
    probe = ("from magcal import _jit; import magcal.calibration; "
             "print(_jit.backend() + ': ' + _jit.aot_reason())")
    return subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          env=env, check=True).stdout.strip()


def fresh_install(recording: Path, work: Path, runs: int) -> None:
    print("First calibration after an install (NUMBA_CACHE_DIR empty):")
    for label, extra in (("as installed", {}), ("JIT only", {"MAGCAL_KERNELS": "jit"})):
        print(f"  kernels {label}: {kernel_backend({**os.environ, **extra})}")
        for method in ("2", "refined"):
            walls, noticed = [], []
            for _ in range(runs):
                env = {**os.environ, **extra, "NUMBA_CACHE_DIR": tempfile.mkdtemp(dir=work)}
                wall, done = magcal("calibrate", recording, "--method", method, "-o",
                                    work / "p.json", env=env)
                walls.append(wall)
                noticed.append("compiling the filter kernels" in done.stderr)
            row(f"calibrate --method {method}, fresh, {label}", walls,
                f"fresh {method}" if not extra else "")
            print(f"  {'':44}compile notice on stderr: {any(noticed)}")


def aot_build_time(work: Path) -> None:
    """What the build hook adds to an install: the ahead-of-time build, by hand."""
    started = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "magcal.calibration._aot_build", "--out",
                           str(work / "aot")], capture_output=True, text=True)
    wall = time.perf_counter() - started
    status = "built" if done.returncode == 0 else f"FAILED: {done.stderr.strip()[-200:]}"
    print(f"Ahead-of-time build (what an install adds): {wall:.1f} s wall, {status}")


def fresh_venv(recording: Path, work: Path) -> None:
    """A clean clone, a new venv, the README's install, the first calibration with it."""
    clone, venv = work / "clone", work / "venv"
    subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True)
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    started = time.perf_counter()
    done = subprocess.run([str(venv / "bin" / "pip"), "install", "-v", "-e", ".[test]"],
                          cwd=clone, capture_output=True, text=True)
    install = time.perf_counter() - started
    if done.returncode != 0:
        raise SystemExit(f"pip install failed:\n{done.stderr[-2000:]}")
    hook = [line.strip() for line in (done.stdout + done.stderr).splitlines()
            if line.strip().startswith("magcal:")]
    print(f"New venv, pip install -e .[test] from a clean clone: {install:.0f} s wall")
    print(f"  build hook: {hook[-1] if hook else 'said nothing'}")
    dirty = subprocess.run(["git", "status", "--short"], cwd=clone, capture_output=True,
                           text=True).stdout.strip()
    print(f"  git status after the install: {dirty or 'clean'}")
    started = time.perf_counter()
    first = subprocess.run([str(venv / "bin" / "magcal"), "calibrate", str(recording),
                            "--method", "2", "-o", str(work / "venv.json")],
                           capture_output=True, text=True, check=True)
    row("  first magcal calibrate --method 2 (whole)", [time.perf_counter() - started],
        "fresh 2")
    print(f"  {'':44}{first.stdout.strip().splitlines()[-1]}")


def where_time_goes(recording: Path) -> None:
    print("Where a warm calibrate's time goes (one fresh process each, in-process timers):")
    for method in ("2", "refined"):
        probe = subprocess.run([sys.executable, "-c", PROBE, str(recording), method],
                               capture_output=True, text=True, check=True)
        info = json.loads(probe.stdout)
        numba = (f"numba start {info['numba_start']:.3f} s, " if info["backend"] == "jit"
                 else "")
        print(f"  method {method} ({info['backend']}, numba imported: "
              f"{info['numba_imported']}): imports {info['imports']:.3f} s, load recording "
              f"{info['load_recording']:.3f} s, {numba}first calibrate {info['first_call']:.3f} s"
              f" (kernel loads included), warm calibrate {info['warm_call']:.3f} s")
        used = {k: v for k, v in info["kernels"].items() if v.get("aot") or v["signatures"]}
        print("    kernels used: " + ", ".join(
            f"{k} (ahead of time)" if v.get("aot") else
            f"{k} ({v['signatures']} sig, cache hits {v['cache_hits']}, misses "
            f"{v['cache_misses']})" for k, v in used.items()))
        unused = sorted(set(info["kernels"]) - set(used))
        print(f"    not loaded: {', '.join(unused) or '-'}")


if __name__ == "__main__":
    main()
