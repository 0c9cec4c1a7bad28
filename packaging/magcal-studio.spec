# -*- mode: python ; coding: utf-8 -*-
"""PyInstaller spec: one-folder bundle ``magcal-studio/`` holding two executables.

- ``magcal-studio``: the desktop app (windowed), ``magcal_studio.__main__:main``;
- ``magcal``: the command line (console), ``magcal.cli:main``, e.g. ``magcal demo``.

Both share one ``_internal/`` folder (libraries, Qt, ``magcal/_resources``), so the CLI costs
only its own small archive of Python modules. Two executables rather than one that switches
on its name: Windows needs a console executable for the CLI and a windowed one for the app.

Build with ``bash packaging/build.sh`` (Linux), or on any platform
``pyinstaller --noconfirm packaging/magcal-studio.spec``. Runs in the build environment, not in
the bundle; PyInstaller provides ``SPECPATH``, ``workpath`` and the build classes.
"""

import importlib.util
import subprocess
import sys
from pathlib import Path

ROOT = Path(SPECPATH).resolve().parent
PACKAGING = ROOT / "packaging"
sys.path.insert(0, str(ROOT))
from magcal import __version__  # noqa: E402  (the one place the version is defined)
from magcal.cli import command_modules  # noqa: E402

APP_NAME = "magcal-studio"
CLI_NAME = "magcal"

# resources/ goes where magcal.resources.resource_dir() looks first: magcal/_resources.
DATAS = [(str(ROOT / "resources"), "magcal/_resources")]

# numba caches compiled kernels keyed on their source file, so the kernel modules ship as
# .py files (loaded from disk, not from the archive); the runtime hook sends the cache to the
# user's cache folder.
NUMBA_SOURCES = {"magcal.calibration": "py"}
RUNTIME_HOOKS = [str(PACKAGING / "rthook_numba_cache.py")]
# The filter kernels compiled ahead of time (build.sh builds them first), imported by name at
# run time, so named here; magcal falls back to numba's JIT when they are missing. Their
# digest is checked against the kernel sources shipped as .py above.
AOT_KERNELS = "magcal.calibration._kernels_aot"
# The CLI imports only the chosen sub-command's module, by name (magcal.cli.COMMANDS).
CLI_MODULES = [f"magcal.cli.{name}" for name in command_modules()]
HIDDEN_IMPORTS = CLI_MODULES + ([AOT_KERNELS] if importlib.util.find_spec(AOT_KERNELS) else [])

# Qt modules the app does not use (it needs QtCore, QtGui, QtWidgets, QtSvg for pyqtgraph's
# SVG export, QtOpenGL/QtOpenGLWidgets for pyqtgraph.opengl), and other GUI stacks.
UNUSED_QT = [f"PySide6.{name}" for name in (
    "Qt3DCore", "QtBluetooth", "QtCharts", "QtConcurrent", "QtDBus", "QtDesigner", "QtHelp",
    "QtLabsStyleKit", "QtMultimedia", "QtNetwork", "QtPdf", "QtPrintSupport", "QtQml",
    "QtQmlFeatures", "QtQuick", "QtQuickControls2", "QtQuickTest", "QtQuickWidgets", "QtSql",
    "QtSvgWidgets", "QtTest", "QtUiTools", "QtWebEngineCore", "QtWebEngineWidgets", "QtXml")]
# Optional imports of our dependencies that magcal never exercises (jsonschema's remote
# references pull requests/cryptography; numba reads an optional YAML config).
UNUSED_PYTHON = ["tkinter", "matplotlib", "IPython", "pandas", "PyQt5", "PyQt6", "PySide2",
                 "pytest", "_pytest", "pytestqt", "requests", "urllib3", "cryptography",
                 "yaml", "jinja2", "PIL", "numba.tests"]
GUI_ONLY = ["PySide6", "shiboken6", "pyqtgraph", "OpenGL", "magcal_studio"]


def rendered_icons() -> Path:
    """PNG and ICO drawn from resources/icons/magcal.svg by Qt, in the build folder."""
    out = Path(workpath) / "icons"
    subprocess.run([sys.executable, str(PACKAGING / "render_icon.py"), str(out)], check=True)
    return out


def analysis(script: str, excludes: list) -> Analysis:
    return Analysis(
        [str(PACKAGING / script)],
        pathex=[str(ROOT), str(ROOT / "app")],
        datas=DATAS,
        runtime_hooks=RUNTIME_HOOKS,
        hiddenimports=HIDDEN_IMPORTS,
        excludes=UNUSED_PYTHON + excludes,
        module_collection_mode=NUMBA_SOURCES,
    )


def executable(built: Analysis, name: str, console: bool) -> EXE:
    return EXE(
        PYZ(built.pure),
        built.scripts,
        exclude_binaries=True,
        name=name,
        console=console,
        icon=EXE_ICON,
        upx=False,
    )


icons = rendered_icons()
# Executables carry an icon only on Windows; macOS takes it from the .app, Linux from the
# desktop entry (packaging/magcal-studio.desktop).
EXE_ICON = str(icons / "magcal-studio.ico") if sys.platform == "win32" else None
studio = analysis("launch_studio.py", UNUSED_QT)
cli = analysis("launch_cli.py", UNUSED_QT + GUI_ONLY)

bundle = COLLECT(
    executable(studio, APP_NAME, console=False),
    executable(cli, CLI_NAME, console=True),
    studio.binaries, studio.datas,
    cli.binaries, cli.datas,
    name=APP_NAME,
    upx=False,
)

if sys.platform == "darwin":
    app = BUNDLE(
        bundle,
        name="magcal Studio.app",
        icon=str(icons / "magcal-studio.png"),
        bundle_identifier="org.magcal.studio",
        version=__version__,
    )
