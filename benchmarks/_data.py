"""Where the shared real recordings are: ``../shared/data`` beside the checkout (CI lays them
there), or the folder named by ``$MAGCAL_SHARED_DATA``.

Development data, not part of the library: the benchmarks import this module (their folder is
on ``sys.path`` when run as scripts) and ``tests/conftest.py`` loads the same file.
"""

from __future__ import annotations

import os
from pathlib import Path

ENV = "MAGCAL_SHARED_DATA"
REPO = Path(__file__).resolve().parents[1]


def shared_data_dir() -> Path:
    """``$MAGCAL_SHARED_DATA`` when set (and not empty), else ``../shared/data``."""
    return Path(os.environ.get(ENV) or REPO.parent / "shared" / "data")
