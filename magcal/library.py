"""The profile library: profiles saved per sensor unit and date in the user data directory
(``profiles/<unit id>/<date>_<athlete>_<segment>_<method>.json``), listed per unit, newest
first. Core, so that the command line and the app share it.

The data directory is the platform's user data folder for ``magcal`` (platformdirs:
``~/.local/share/magcal`` on Linux, ``%LOCALAPPDATA%\\magcal`` on Windows), or
``$MAGCAL_DATA_DIR`` (tests, portable installs).
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass
from pathlib import Path

import platformdirs

from .errors import InputError
from .profile import read_profile, write_profile

DATA_DIR_ENV = "MAGCAL_DATA_DIR"
UNKNOWN_UNIT = "unknown-unit"


def data_dir() -> Path:
    """The user data directory (created on first use)."""
    override = os.environ.get(DATA_DIR_ENV)
    path = Path(override) if override else Path(platformdirs.user_data_dir("magcal", False))
    path.mkdir(parents=True, exist_ok=True)
    return path


def profiles_dir() -> Path:
    path = data_dir() / "profiles"
    path.mkdir(exist_ok=True)
    return path


def recordings_dir() -> Path:
    path = data_dir() / "recordings"
    path.mkdir(exist_ok=True)
    return path


@dataclass
class LibraryEntry:
    path: Path
    unit_id: str
    created_utc: str = ""
    athlete_id: str = ""
    segment: str = ""
    method: str = ""
    doc: dict | None = None
    error: str = ""  # why the file cannot be read (it is listed anyway, to be deleted)


def _safe(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "-", text).strip("-") or "none"


def profile_path(doc: dict, root: Path | None = None) -> Path:
    """Where a profile document goes in the library: the same document saved twice keeps its
    one file; a different one with the same name gets a new name."""
    unit = doc.get("sensor", {}).get("unit_id") or UNKNOWN_UNIT
    subject = doc.get("subject", {})
    stamp = doc["created_utc"][:19].replace(":", "")
    name = "_".join(_safe(s) for s in (stamp, subject.get("athlete_id", ""),
                                       subject.get("segment", ""), doc["method"]))
    folder = (root or profiles_dir()) / _safe(unit)
    path, n = folder / f"{name}.json", 1
    while path.exists() and not _same_document(path, doc):
        n += 1
        path = folder / f"{name}-{n}.json"
    return path


def _same_document(path: Path, doc: dict) -> bool:
    try:
        return json.loads(path.read_text(encoding="utf-8")) == doc
    except (OSError, ValueError):
        return False


def save_to_library(doc: dict, root: Path | None = None) -> Path:
    path = profile_path(doc, root)
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_profile(doc, path)


def read_entry(path: Path) -> LibraryEntry:
    try:
        doc = read_profile(path)
    except InputError as exc:
        return LibraryEntry(path, path.parent.name, error=str(exc))
    subject = doc.get("subject", {})
    return LibraryEntry(path, doc.get("sensor", {}).get("unit_id") or UNKNOWN_UNIT,
                        doc.get("created_utc", ""), subject.get("athlete_id", ""),
                        subject.get("segment", ""), doc.get("method", ""), doc)


def list_library(root: Path | None = None) -> dict[str, list[LibraryEntry]]:
    """Entries per unit id, newest first."""
    by_unit: dict[str, list[LibraryEntry]] = {}
    for path in sorted((root or profiles_dir()).glob("*/*.json")):
        entry = read_entry(path)
        by_unit.setdefault(entry.unit_id, []).append(entry)
    for entries in by_unit.values():
        entries.sort(key=lambda e: e.created_utc, reverse=True)
    return dict(sorted(by_unit.items()))


def delete_entry(entry: LibraryEntry) -> None:
    entry.path.unlink(missing_ok=True)
    if entry.path.parent.is_dir() and not any(entry.path.parent.iterdir()):
        entry.path.parent.rmdir()

