"""The profile library: profiles saved per sensor unit and date in the user data directory
(``profiles/<unit id>/<date>_<athlete>_<segment>_<method>.json``)."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from magcal.errors import InputError
from magcal.profile import read_profile, write_profile

from .settings import profiles_dir

UNKNOWN_UNIT = "unknown-unit"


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
    """Where a profile document goes in the library (a new name if that exists)."""
    unit = doc.get("sensor", {}).get("unit_id") or UNKNOWN_UNIT
    subject = doc.get("subject", {})
    stamp = doc["created_utc"][:19].replace(":", "")
    name = "_".join(_safe(s) for s in (stamp, subject.get("athlete_id", ""),
                                       subject.get("segment", ""), doc["method"]))
    folder = (root or profiles_dir()) / _safe(unit)
    path, n = folder / f"{name}.json", 1
    while path.exists():
        n += 1
        path = folder / f"{name}-{n}.json"
    return path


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
