"""Smoke test of a built bundle: ``python packaging/smoke_test.py dist/magcal-studio``.

Checks, with the bundle's own executables and no Python environment around them:
1. ``magcal --version`` prints the expected version (``--expect-version``);
2. ``magcal demo`` runs the whole pipeline and prints both tables;
3. ``magcal-studio --self-test`` opens the main window on the simulated unit (offscreen Qt
   platform), sees samples arrive and the plots redraw, and exits 0;
4. nothing was written into the bundle (numba's cache goes to the user's cache folder).
Then prints the median start-up times of ``magcal --version`` and ``--self-test``.
Each check runs with fresh, empty cache, config and data folders, as on a new lab PC.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

DEMO_TIMEOUT_S = 600  # the demo runs every method (and compiles the kernels without AOT)
APP_TIMEOUT_S = 120
SUFFIX = ".exe" if sys.platform == "win32" else ""


class SmokeTestFailure(Exception):
    pass


def executables(bundle: Path) -> tuple[Path, Path]:
    """(CLI, app) of a bundle folder (on macOS, of ``magcal Studio.app``)."""
    folder = bundle / "Contents" / "MacOS" if bundle.suffix == ".app" else bundle
    cli, app = folder / f"magcal{SUFFIX}", folder / f"magcal-studio{SUFFIX}"
    for exe in (cli, app):
        if not exe.is_file():
            raise SmokeTestFailure(f"{exe} is missing: build the bundle first "
                                   "(bash packaging/build.sh)")
    return cli, app


def fresh_user_environment(home: Path) -> dict[str, str]:
    """An environment whose per-user folders are empty, and Qt on the offscreen platform."""
    env = dict(os.environ, QT_QPA_PLATFORM="offscreen", HOME=str(home),
               XDG_CACHE_HOME=str(home / "cache"), XDG_CONFIG_HOME=str(home / "config"),
               XDG_DATA_HOME=str(home / "data"), LOCALAPPDATA=str(home / "local"),
               APPDATA=str(home / "roaming"))
    for variable in ("PYTHONPATH", "PYTHONHOME", "NUMBA_CACHE_DIR"):
        env.pop(variable, None)
    return env


def run(command: list, env: dict, timeout: float) -> tuple[subprocess.CompletedProcess, float]:
    start = time.perf_counter()
    try:
        done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        raise SmokeTestFailure(f"{Path(command[0]).name} {' '.join(command[1:])} "
                               f"did not finish within {timeout:.0f} s") from None
    elapsed = time.perf_counter() - start
    if done.returncode != 0:
        raise SmokeTestFailure(f"{Path(command[0]).name} {' '.join(command[1:])} exited "
                               f"{done.returncode}: {done.stderr.strip()[-2000:]}")
    return done, elapsed


def files_of(bundle: Path) -> set[Path]:
    return set(bundle.rglob("*"))


def check(bundle: Path, expect_version: str | None, runs: int) -> dict[str, float]:
    """Run checks 1-4; return the median start-up times in seconds."""
    cli, app = executables(bundle)
    shipped = files_of(bundle)
    with tempfile.TemporaryDirectory(prefix="magcal-smoke-") as tmp:
        env = fresh_user_environment(Path(tmp))
        version, _ = run([cli, "--version"], env, APP_TIMEOUT_S)
        if expect_version and version.stdout.strip() != f"magcal {expect_version}":
            raise SmokeTestFailure(f"magcal --version printed {version.stdout.strip()!r}, "
                                   f"expected 'magcal {expect_version}'")
        print(f"ok  {version.stdout.strip()}")
        demo, demo_s = run([cli, "demo"], env, DEMO_TIMEOUT_S)
        for table in ("Table 1", "Table 2"):
            if table not in demo.stdout:
                raise SmokeTestFailure(f"magcal demo printed no {table}: {demo.stdout[-500:]}")
        print(f"ok  magcal demo ({demo_s:.0f} s, first run)")
        selftest, _ = run([app, "--self-test"], env, APP_TIMEOUT_S)
        print(f"ok  magcal-studio --self-test: {selftest.stdout.strip()}")
        times = {"magcal --version": [run([cli, "--version"], env, APP_TIMEOUT_S)[1]
                                      for _ in range(runs)],
                 "magcal-studio --self-test": [run([app, "--self-test"], env, APP_TIMEOUT_S)[1]
                                               for _ in range(runs)]}
    written = sorted(str(path.relative_to(bundle)) for path in files_of(bundle) - shipped)
    if written:
        raise SmokeTestFailure(f"running the bundle wrote into it: {written[:5]}")
    print("ok  nothing written into the bundle")
    return {name: statistics.median(values) for name, values in times.items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("bundle", type=Path, help="the bundle folder, e.g. dist/magcal-studio")
    parser.add_argument("--expect-version", help="the version magcal --version must print")
    parser.add_argument("--runs", type=int, default=3, help="timed runs per start-up (median)")
    args = parser.parse_args(argv)
    try:
        medians = check(args.bundle, args.expect_version, args.runs)
    except SmokeTestFailure as failure:
        print(f"smoke test FAILED: {failure}", file=sys.stderr)
        return 1
    for name, seconds in medians.items():
        print(f"start-up  {name:28s} median {seconds:5.2f} s over {args.runs} runs")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
