"""Build the filter kernels ahead of time (numba.pycc) into ``_kernels_aot``, an extension module.

    python -m magcal.calibration._aot_build [--out DIR]

The kernels are the JIT kernels' own source: every kernel declared with an ``aot`` signature
(:func:`magcal._jit.njit`) is exported, the helpers it calls are compiled into it, and the
digest of the kernel sources is compiled in as ``source_digest()`` so that a later edit of a
kernel makes the module stale (the JIT is then used). Needs numba, setuptools and a C compiler
at build time only; the module needs neither numba nor a compiler to run. The install runs
this (``hatch_build.py``); a failed build leaves the package on numba's JIT.

The exported functions release the GIL while they compute, as the JIT kernels do
(``nogil``), so that the app's worker threads leave its event loop free.

Run as a module it starts itself as a script in a fresh interpreter: the kernel modules must
be imported with numba's JIT (``MAGCAL_KERNELS=jit``) and without the package's other
imports (the build environment of an install has numba, numpy and setuptools, not scipy).
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
import types
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent  # magcal/calibration
ROOT = PACKAGE_DIR.parent.parent
MODULE_NAME = "_kernels_aot"
FAILED = "magcal: the filter kernels could not be compiled ahead of time"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=PACKAGE_DIR,
                        help="folder for the extension module (default: beside this file)")
    parser.add_argument("--cpu", default="",
                        help="LLVM target CPU, e.g. host (default: the platform's baseline, "
                             "so that the module runs on any machine of this platform)")
    args = parser.parse_args(argv)
    if __package__:  # imported as magcal.calibration._aot_build: build in a clean interpreter
        return run_build(args.out, cpu=args.cpu)
    os.environ["MAGCAL_KERNELS"] = "jit"  # this interpreter: the kernels from numba's JIT
    started = time.perf_counter()
    try:
        path = build(args.out, cpu=args.cpu)
    except Exception as exc:  # one line for the install's warning (no compiler, ...)
        first = re.split(r"(?<=\.)\s", str(exc).strip(), maxsplit=1)[0]
        print(f"{FAILED}: {type(exc).__name__}: {first}", file=sys.stderr)
        return 1
    print(f"built {path.name} in {time.perf_counter() - started:.0f} s")
    return 0


def run_build(out: Path, cpu: str = "", **run_options) -> int:
    """Build in a fresh interpreter (JIT kernels, no package imports); its exit status."""
    with tempfile.TemporaryDirectory(prefix="magcal-aot-cache-") as cache:
        env = {**os.environ, "MAGCAL_KERNELS": "jit", "NUMBA_CACHE_DIR": cache}
        return subprocess.run([sys.executable, str(Path(__file__).resolve()), "--out",
                               str(out), "--cpu", cpu], env=env, **run_options).returncode


def build(out: Path, cpu: str = "") -> Path:
    """Compile the exported kernels into ``out``; returns the module's path."""
    kernels = _import_kernels()
    from numba.pycc import CC, compiler

    from magcal import _jit

    cc = CC(MODULE_NAME, source_module=kernels)
    cc.verbose = False
    cc.target_cpu = cpu
    for func, signature in _jit.AOT_KERNELS.values():
        cc.export(func.__name__, signature)(func)
    digest = _jit.source_digest()

    def source_digest():
        return digest

    cc.export("source_digest", "i8()")(source_digest)
    out.mkdir(parents=True, exist_ok=True)
    final = out / cc.output_file
    with tempfile.TemporaryDirectory(dir=out, prefix=".aot-") as staging:
        cc.output_dir = staging
        with _releasing_gil(compiler):
            cc.compile()
        os.replace(Path(staging) / cc.output_file, final)  # never a half-written module
    return final


def _import_kernels() -> types.ModuleType:
    """The kernel modules with numba's JIT, without ``magcal.calibration``'s own imports."""
    if os.environ.get("MAGCAL_KERNELS") != "jit":
        raise RuntimeError("the build needs MAGCAL_KERNELS=jit (run_build sets it)")
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    import magcal

    package = types.ModuleType("magcal.calibration")
    package.__path__ = [str(PACKAGE_DIR)]
    sys.modules["magcal.calibration"] = package
    magcal.calibration = package
    import magcal.calibration._ekf_kernel
    import magcal.calibration._refined_kernel as refined

    return refined


class _releasing_gil:
    """pycc builds its wrappers with the GIL held throughout; the kernels' JIT versions
    release it (``nogil``). pycc's flags are numba's ``Flags``: these set ``release_gil``."""

    def __init__(self, compiler_module):
        self.module, self.original = compiler_module, compiler_module.Flags

    def __enter__(self):
        original = self.original

        def flags():
            made = original()
            made.release_gil = True
            return made

        self.module.Flags = flags

    def __exit__(self, *exc):
        self.module.Flags = self.original


if __name__ == "__main__":
    if not __package__:  # run as a script: this folder is not a place to import from
        sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != PACKAGE_DIR]
    sys.exit(main())
