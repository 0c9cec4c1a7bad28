"""PyInstaller runtime hook: keep numba's compiled-kernel cache out of the bundle.

numba caches beside a kernel's source when that folder is writable, i.e. inside the
unpacked bundle, which may be shared, read-only or replaced by the next release. Point it to
the user's cache folder instead, unless the user chose one with ``NUMBA_CACHE_DIR``.
"""

import os
import sys
from pathlib import Path


def _user_cache_dir() -> Path:
    if sys.platform == "darwin":
        return Path.home() / "Library" / "Caches"
    variable, fallback = (("LOCALAPPDATA", "AppData/Local") if sys.platform == "win32"
                          else ("XDG_CACHE_HOME", ".cache"))
    # An empty or relative value is ignored (XDG rule): numba would resolve it against the
    # working directory, or fall back to the bundle.
    chosen = Path(os.environ.get(variable, ""))
    return chosen if chosen.is_absolute() else Path.home() / fallback


os.environ.setdefault("NUMBA_CACHE_DIR", str(_user_cache_dir() / "magcal" / "numba"))
