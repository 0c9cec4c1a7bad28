"""Build hook: the filter kernels compiled ahead of time at install (wheels and editable installs).

Runs ``magcal/calibration/_aot_build.py`` (numba.pycc, needs a C compiler), so that the first
calibration after an install loads machine code instead of compiling for tens of seconds. If
that fails (no compiler), one warning, and the package runs on numba's JIT as before.
``MAGCAL_AOT=0`` skips it.

- editable installs: the module is written beside the kernel sources (git-ignored);
- wheels: into a temporary folder, shipped as ``magcal/calibration/``, and the wheel is tagged
  for this platform and Python.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from hatchling.builders.hooks.plugin.interface import BuildHookInterface

BUILD_SCRIPT = Path("magcal") / "calibration" / "_aot_build.py"
PACKAGE_PATH = "magcal/calibration"


class AotKernelsHook(BuildHookInterface):
    PLUGIN_NAME = "custom"

    def initialize(self, version: str, build_data: dict) -> None:
        if self.target_name != "wheel" or os.environ.get("MAGCAL_AOT", "1") == "0":
            return
        root = Path(self.root)
        editable = version == "editable"
        out = root / PACKAGE_PATH if editable else Path(tempfile.mkdtemp(prefix="magcal-aot-"))
        self._staging = None if editable else out
        started = time.perf_counter()
        built = self._build(root, out)
        if built is None:
            return
        self.app.display_info(f"magcal: filter kernels compiled ahead of time "
                              f"({built.name}, {time.perf_counter() - started:.0f} s)")
        if not editable:
            build_data["force_include"][str(built)] = f"{PACKAGE_PATH}/{built.name}"
        build_data["pure_python"] = False
        build_data["infer_tag"] = True

    def finalize(self, version: str, build_data: dict, artifact_path: str) -> None:
        if getattr(self, "_staging", None) is not None:  # the wheel holds its copy now
            shutil.rmtree(self._staging, ignore_errors=True)

    def _build(self, root: Path, out: Path) -> Path | None:
        with tempfile.TemporaryDirectory(prefix="magcal-aot-cache-") as cache:
            env = {**os.environ, "MAGCAL_KERNELS": "jit", "NUMBA_CACHE_DIR": cache}
            done = subprocess.run([sys.executable, str(root / BUILD_SCRIPT), "--out", str(out)],
                                  cwd=root, env=env, capture_output=True, text=True)
        built = sorted(out.glob("_kernels_aot.*"))
        if done.returncode != 0 or not built:
            last = (done.stderr.strip().splitlines() or ["no output"])[-1]
            if not last.startswith("magcal:"):  # not the build's own one-line reason
                last = f"magcal: the filter kernels could not be compiled ahead of time ({last})"
            self.app.display_warning(f"{last}; numba will compile them at first use instead")
            return None
        return built[0]
