"""Packaging: static checks of the PyInstaller spec, entry scripts, desktop entry and version.

The spec is executed with stand-ins for PyInstaller's build classes, so these tests run in
a second without PyInstaller. The real bundle build (minutes, ~500 MB) runs only with
``MAGCAL_BUILD_BUNDLE=1``.
"""

from __future__ import annotations

import ast
import configparser
import importlib.util
import os
import re
import runpy
import shutil
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

import magcal
from magcal import resources
from magcal.cli import main as cli_main

ROOT = Path(__file__).resolve().parent.parent
PACKAGING = ROOT / "packaging"
SPEC = PACKAGING / "magcal-studio.spec"


class _Recorder:
    """Stand-in for PyInstaller's spec classes: records its arguments."""

    made: list = []

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs
        self.pure, self.binaries, self.datas = [], [], kwargs.get("datas", [])
        self.scripts = args[0] if args else []
        self.made.append(self)


def _build_classes():
    return {name: type(name, (_Recorder,), {"made": []})
            for name in ("Analysis", "PYZ", "EXE", "COLLECT", "BUNDLE")}


@pytest.fixture
def spec(tmp_path, monkeypatch):
    """The spec run as PyInstaller runs it; the icon rendering (Qt) is recorded, not run."""
    rendered = []
    monkeypatch.setattr(subprocess, "run", lambda command, **kw: rendered.append(command))
    classes = _build_classes()
    namespace = dict(classes, SPECPATH=str(PACKAGING), workpath=str(tmp_path),
                     __file__=str(SPEC), __name__="__main__")
    exec(compile(SPEC.read_text(), str(SPEC), "exec"), namespace)
    return SimpleNamespace(namespace=namespace, rendered=rendered,
                           **{name: cls.made for name, cls in classes.items()})


def _analysis_of(spec, script: str):
    (found,) = [a for a in spec.Analysis if Path(a.args[0][0]).name == script]
    return found


def test_spec_builds_two_executables_in_one_folder(spec):
    executables = {exe.kwargs["name"]: exe.kwargs for exe in spec.EXE}
    assert executables.keys() == {"magcal-studio", "magcal"}
    assert executables["magcal-studio"]["console"] is False  # windowed app
    assert executables["magcal"]["console"] is True
    (bundle,) = spec.COLLECT
    assert bundle.kwargs["name"] == "magcal-studio"
    assert all(exe in bundle.args for exe in spec.EXE)
    assert all(exe.kwargs.get("exclude_binaries") for exe in spec.EXE)  # one-folder


def _imported_entry_point(script: Path) -> str:
    """``module:function`` that an entry script imports and runs."""
    (imported,) = [node for node in ast.walk(ast.parse(script.read_text()))
                   if isinstance(node, ast.ImportFrom)]
    return f"{imported.module}:{imported.names[0].name}"


def test_entry_scripts_run_the_projects_entry_points(spec):
    tomllib = pytest.importorskip("tomllib", reason="Python >= 3.11 reads pyproject.toml")
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    expected = {"launch_studio.py": project["gui-scripts"]["magcal-studio"],
                "launch_cli.py": project["scripts"]["magcal"]}
    for script, entry_point in expected.items():
        analysed = Path(_analysis_of(spec, script).args[0][0])
        assert analysed.is_file()
        assert _imported_entry_point(analysed) == entry_point


def test_resources_land_where_resource_dir_looks_first(spec, tmp_path):
    (datas,) = {tuple(map(tuple, a.kwargs["datas"])) for a in spec.Analysis}
    assert (str(ROOT / "resources"), "magcal/_resources") in datas
    # The bundle's layout, with magcal.resources' own lookup.
    package = tmp_path / "bundle" / "magcal"
    shutil.copytree(ROOT / "resources", package / "_resources")
    shutil.copy(Path(resources.__file__), package / "resources.py")
    loader = importlib.util.spec_from_file_location("bundled_resources", package / "resources.py")
    bundled = importlib.util.module_from_spec(loader)
    loader.loader.exec_module(bundled)
    assert bundled.resource_dir() == package / "_resources"
    assert bundled.resource_path("sensors", "kondo-paper.json").is_file()
    assert bundled.resource_path("icons", "magcal.svg").is_file()


def _qt_modules_imported_by(folder: Path) -> set[str]:
    pattern = re.compile(r"(?:from|import)\s+PySide6\.(Qt\w+)|from\s+PySide6\s+import\s+([\w, ]+)")
    found = set()
    for source in folder.rglob("*.py"):
        for dotted, listed in pattern.findall(source.read_text()):
            found |= {dotted} if dotted else {name.strip() for name in listed.split(",")}
    return {f"PySide6.{name}" for name in found if name}


def test_no_qt_module_the_app_or_pyqtgraph_uses_is_excluded(spec):
    # pyqtgraph imports these through pyqtgraph.Qt (SVG export, pyqtgraph.opengl)
    used = (_qt_modules_imported_by(ROOT / "app" / "magcal_studio")
            | {"PySide6.QtSvg", "PySide6.QtOpenGL", "PySide6.QtOpenGLWidgets"})
    assert {"PySide6.QtCore", "PySide6.QtGui", "PySide6.QtWidgets"} <= used
    excluded = set(_analysis_of(spec, "launch_studio.py").kwargs["excludes"])
    assert used.isdisjoint(excluded)
    assert {"PySide6.QtQuick", "PySide6.QtQml", "PySide6.QtNetwork"} <= excluded


def test_cli_executable_stays_free_of_qt(spec):
    excluded = set(_analysis_of(spec, "launch_cli.py").kwargs["excludes"])
    assert {"PySide6", "pyqtgraph", "magcal_studio"} <= excluded


def test_every_cached_numba_kernel_ships_its_source(spec):
    """numba locates its cache by the kernel's source file: without it, import fails."""
    kernels = [path for path in (ROOT / "magcal").rglob("*.py")
               if "cache=True" in path.read_text()]
    assert kernels
    for analysis in spec.Analysis:
        modes = analysis.kwargs["module_collection_mode"]
        hooks = [Path(hook).name for hook in analysis.kwargs["runtime_hooks"]]
        assert "rthook_numba_cache.py" in hooks
        for kernel in kernels:
            module = ".".join(kernel.relative_to(ROOT).with_suffix("").parts)
            covering = [name for name in modes if module == name or module.startswith(name + ".")]
            assert covering and modes[covering[0]] == "py", module


@pytest.mark.skipif(sys.platform in ("win32", "darwin"), reason="XDG cache folder rule")
@pytest.mark.parametrize("xdg_cache_home", ["", "relative/cache", None])
def test_numba_cache_hook_picks_an_absolute_user_folder(monkeypatch, tmp_path, xdg_cache_home):
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    if xdg_cache_home is None:
        monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    else:
        monkeypatch.setenv("XDG_CACHE_HOME", xdg_cache_home)
    runpy.run_path(str(PACKAGING / "rthook_numba_cache.py"))
    assert Path(os.environ["NUMBA_CACHE_DIR"]) == tmp_path / ".cache" / "magcal" / "numba"


def test_numba_cache_hook_respects_the_users_choices(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "chosen"))
    runpy.run_path(str(PACKAGING / "rthook_numba_cache.py"))
    assert os.environ["NUMBA_CACHE_DIR"] == str(tmp_path / "chosen")


def test_icon_is_rendered_from_the_svg_into_the_build_folder(spec, tmp_path):
    (command,) = spec.rendered
    assert Path(command[1]) == PACKAGING / "render_icon.py"
    assert Path(command[2]) == tmp_path / "icons"


def test_render_icon_draws_the_svg(tmp_path):
    pytest.importorskip("PySide6.QtSvg")
    from PySide6.QtGui import QImage
    subprocess.run([sys.executable, str(PACKAGING / "render_icon.py"), str(tmp_path)],
                   check=True, env=dict(os.environ, QT_QPA_PLATFORM="offscreen"))
    image = QImage(str(tmp_path / "magcal-studio.png"))
    assert (image.width(), image.height()) == (256, 256)
    assert image.pixelColor(128, 20).alpha() == 255  # the tile, drawn
    assert image.pixelColor(1, 1).alpha() == 0  # outside the rounded corner
    assert (tmp_path / "magcal-studio.ico").stat().st_size > 0


def test_desktop_entry_launches_the_bundled_app(spec):
    entry = configparser.ConfigParser(interpolation=None)
    entry.optionxform = str
    entry.read(PACKAGING / "magcal-studio.desktop")
    desktop = entry["Desktop Entry"]
    assert desktop["Type"] == "Application" and desktop["Terminal"] == "false"
    assert desktop["Exec"] == desktop["Icon"] == spec.COLLECT[0].kwargs["name"]
    installer = (PACKAGING / "install-desktop-entry.sh").read_text()
    assert f"{desktop['Icon']}.png" in installer and "^Exec=magcal-studio" in installer


def test_version_is_defined_in_one_place():
    tomllib = pytest.importorskip("tomllib", reason="Python >= 3.11 reads pyproject.toml")
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "version" in pyproject["project"]["dynamic"]
    assert pyproject["tool"]["hatch"]["version"]["path"] == "magcal/__init__.py"
    literal = re.compile(rf"""["']{re.escape(magcal.__version__)}["']""")
    sources = [path for folder in ("magcal", "app", "packaging")
               for path in (ROOT / folder).rglob("*")
               if path.suffix in {".py", ".spec", ".sh", ".desktop", ".json"}]
    holders = [path.relative_to(ROOT).as_posix() for path in sources
               if literal.search(path.read_text())]
    assert holders == ["magcal/__init__.py"]


def test_cli_and_app_print_that_version(capsys):
    with pytest.raises(SystemExit) as exited:
        cli_main(["--version"])
    assert exited.value.code == 0
    assert capsys.readouterr().out.strip() == f"magcal {magcal.__version__}"
    studio = pytest.importorskip("magcal_studio.__main__")
    with pytest.raises(SystemExit):
        studio.parse_args(["--version"])
    assert capsys.readouterr().out.strip() == f"magcal {magcal.__version__}"


@pytest.mark.slow
@pytest.mark.skipif(os.environ.get("MAGCAL_BUILD_BUNDLE") != "1",
                    reason="builds the ~500 MB bundle in minutes: set MAGCAL_BUILD_BUNDLE=1")
@pytest.mark.timeout(1800)
def test_build_script_builds_and_smoke_tests_the_bundle():
    pytest.importorskip("PyInstaller")
    done = subprocess.run(["bash", str(PACKAGING / "build.sh")], cwd=ROOT,
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "nothing written into the bundle" in done.stdout
    assert list((ROOT / "dist").glob(f"magcal-studio-{magcal.__version__}-*.tar.gz"))


def test_ahead_of_time_kernels_are_bundled_when_built(spec):
    """The kernels' extension module is imported by name: each executable names it when it
    was built (build.sh builds it), so that the bundle does not compile at first use."""
    built = importlib.util.find_spec("magcal.calibration._kernels_aot") is not None
    for analysis in spec.Analysis:
        assert ("magcal.calibration._kernels_aot" in analysis.kwargs["hiddenimports"]) == built


def test_every_cli_command_module_is_bundled(spec):
    """The CLI imports a sub-command's module by name: PyInstaller finds it only when named."""
    from magcal.cli import command_modules
    for analysis in spec.Analysis:
        hidden = analysis.kwargs["hiddenimports"]
        assert {f"magcal.cli.{name}" for name in command_modules()} <= set(hidden)
