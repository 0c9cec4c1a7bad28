"""The core stays Qt-free: importing every magcal module loads no Qt and no pyqtgraph."""

import pkgutil
import subprocess
import sys

import magcal


def test_core_imports_no_qt():
    modules = [m.name for m in pkgutil.walk_packages(magcal.__path__, "magcal.")
               if m.name != "magcal.__main__"]
    code = ("import importlib, sys\n"
            f"for name in {modules!r}: importlib.import_module(name)\n"
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in "
            "('PySide6', 'PyQt5', 'PyQt6', 'shiboken6', 'pyqtgraph'))\n"
            "print(','.join(bad))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert len(modules) > 10
    assert out.stdout.strip() == "", f"Qt loaded by the core: {out.stdout}"
