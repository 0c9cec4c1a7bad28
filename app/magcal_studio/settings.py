"""Where the application keeps things: QSettings for the window layout and the last port only
(never profiles), and a user data directory for recordings and the profile library.

:func:`isolate` moves both into a folder of their own (the self-test: a run that leaves the
lab's library and the remembered window alone)."""

from __future__ import annotations

import os
from pathlib import Path

from PySide6.QtCore import QSettings

from magcal.library import DATA_DIR_ENV, data_dir, profiles_dir, recordings_dir  # noqa: F401

ORGANISATION, APPLICATION = "magcal", "magcal-studio"
_isolated_file: str | None = None  # the settings file while isolated


def settings() -> QSettings:
    if _isolated_file:
        return QSettings(_isolated_file, QSettings.Format.IniFormat)
    return QSettings(ORGANISATION, APPLICATION)


def isolate(folder: str | Path) -> None:
    """Settings and the data directory (library, recordings) inside ``folder`` from now on,
    for this process and the worker processes it starts."""
    global _isolated_file
    folder = Path(folder)
    _isolated_file = str(folder / f"{APPLICATION}.ini")
    os.environ[DATA_DIR_ENV] = str(folder / "data")


def last_port() -> str:
    return str(settings().value("connect/last_port", "") or "")


def remember_port(port: str) -> None:
    settings().setValue("connect/last_port", port)
