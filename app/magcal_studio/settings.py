"""Where the application keeps things: QSettings for the window layout and the last port only
(never profiles), and a user data directory for recordings and the profile library."""

from __future__ import annotations

import os
from pathlib import Path

from PySide6.QtCore import QSettings, QStandardPaths

ORGANISATION, APPLICATION = "magcal", "magcal-studio"
DATA_DIR_ENV = "MAGCAL_STUDIO_DATA"  # overrides the data directory (tests, portable installs)


def settings() -> QSettings:
    return QSettings(ORGANISATION, APPLICATION)


def data_dir() -> Path:
    """The user data directory (AppDataLocation), created on first use."""
    override = os.environ.get(DATA_DIR_ENV)
    path = Path(override) if override else Path(
        QStandardPaths.writableLocation(QStandardPaths.StandardLocation.AppDataLocation))
    path.mkdir(parents=True, exist_ok=True)
    return path


def recordings_dir() -> Path:
    path = data_dir() / "recordings"
    path.mkdir(exist_ok=True)
    return path


def profiles_dir() -> Path:
    path = data_dir() / "profiles"
    path.mkdir(exist_ok=True)
    return path


def last_port() -> str:
    return str(settings().value("connect/last_port", "") or "")


def remember_port(port: str) -> None:
    settings().setValue("connect/last_port", port)
