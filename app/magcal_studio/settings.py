"""Where the application keeps things: QSettings for the window layout and the last port only
(never profiles), and a user data directory for recordings and the profile library."""

from __future__ import annotations

from PySide6.QtCore import QSettings

from magcal.library import DATA_DIR_ENV, data_dir, profiles_dir, recordings_dir  # noqa: F401

ORGANISATION, APPLICATION = "magcal", "magcal-studio"


def settings() -> QSettings:
    return QSettings(ORGANISATION, APPLICATION)


def last_port() -> str:
    return str(settings().value("connect/last_port", "") or "")


def remember_port(port: str) -> None:
    settings().setValue("connect/last_port", port)
