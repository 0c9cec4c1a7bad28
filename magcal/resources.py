"""Locate files of the top-level ``resources/`` folder, installed or not."""

from __future__ import annotations

from pathlib import Path

_PACKAGE_DIR = Path(__file__).resolve().parent


def resource_dir() -> Path:
    """The resources folder: ``magcal/_resources`` in a wheel, ``resources/`` in a checkout."""
    for candidate in (_PACKAGE_DIR / "_resources", _PACKAGE_DIR.parent / "resources"):
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError(
        "magcal's resources folder is missing: reinstall the package (pip install magcal)"
    )


def resource_path(*parts: str) -> Path:
    return resource_dir().joinpath(*parts)
