"""The core stays Qt-free and the app keeps to magcal's public API.

Two independent checks: import-linter reads every import statement (lazy ones inside
functions too) against the contracts in pyproject.toml; a subprocess imports every magcal
module and looks at what got loaded.
"""

import pkgutil
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import magcal

REPO = Path(__file__).resolve().parents[1]
QT_PACKAGES = ("PySide6", "PyQt5", "PyQt6", "shiboken6", "pyqtgraph", "OpenGL", "magcal_studio")
LINT = ("from importlinter.cli import lint_imports\n"
        "raise SystemExit(lint_imports(config_filename='pyproject.toml', no_cache=True, "
        "no_logo=True))\n")


def test_import_contracts_hold():
    pytest.importorskip("importlinter")
    out = subprocess.run([sys.executable, "-c", LINT], cwd=REPO, capture_output=True,
                         text=True, timeout=120)
    assert "Contracts: 2 kept, 0 broken." in out.stdout, out.stdout + out.stderr
    assert out.returncode == 0


def test_importing_every_core_module_loads_no_qt():
    modules = [m.name for m in pkgutil.walk_packages(magcal.__path__, "magcal.")
               if m.name != "magcal.__main__"]
    code = ("import importlib, sys\n"
            f"for name in {modules!r}: importlib.import_module(name)\n"
            f"bad = sorted(m for m in sys.modules if m.split('.')[0] in {QT_PACKAGES!r})\n"
            "print(','.join(bad))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert len(modules) > 10
    assert out.stdout.strip() == "", f"Qt loaded by the core: {out.stdout}"


def test_ruff_finds_nothing():
    """The lint rules in pyproject.toml hold for the whole tree."""
    ruff = shutil.which("ruff", path=str(Path(sys.executable).parent)) or shutil.which("ruff")
    if ruff is None:
        pytest.skip("ruff is not installed (pip install -e '.[test]' brings it)")
    out = subprocess.run([ruff, "check", "--no-cache", "."], cwd=REPO, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
