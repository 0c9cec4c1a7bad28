"""Output files (CONTRACTS.md 4): checked before any computation starts, then written whole
or not at all (a temporary file in the target folder, then a rename), with the user's normal
permissions (the umask), never 0600.
"""

from __future__ import annotations

import errno
import gzip
import os
import re
import secrets
import stat
from pathlib import Path

from .errors import InputError

REMEDY = "choose another file or folder"


def safe_name(text: str) -> str:
    """A file name from a unit id or port: letters, digits, ``.``, ``_``, ``-``."""
    return re.sub(r"[^A-Za-z0-9._-]+", "-", text).strip("-.") or "unit"


def check_writable(path: str | Path, what: str = "output") -> Path:
    """Raise :class:`InputError` (one line) unless ``path`` can be written; returns it."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise InputError(f"cannot write the {what} {path}: it is a folder; give a file name")
    if not folder.is_dir():
        reason = "is a file" if folder.exists() else "does not exist"
        raise InputError(f"cannot write the {what} {path}: the folder {folder} {reason}: "
                         f"create it or {REMEDY}")
    if path.exists() and not path.stat().st_mode & (stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH):
        raise InputError(f"cannot write the {what} {path}: the file exists and is read-only: "
                         f"{REMEDY}")
    try:  # the only test that holds for every user and file system: create a file there
        _remove(_create_temporary(folder))
    except OSError as exc:
        raise InputError(f"cannot write the {what} {path}: {_reason(exc)}: {REMEDY}") from None
    return path


def write_atomic(path: str | Path, content: str | bytes) -> Path:
    """Write text or bytes (gzip-compressed for ``.gz``) via a temporary file and a rename."""
    return write_together({Path(path): content})[0]


def write_together(files: dict[Path, str | bytes]) -> list[Path]:
    """Write several files so that either all of them appear or none does."""
    written: list[tuple[Path, Path]] = []
    current = None
    try:
        for current, content in files.items():
            written.append((_write_temporary(Path(current), content), Path(current)))
        for temporary, current in written:
            os.replace(temporary, current)
    except OSError as exc:
        for temporary, _ in written:
            _remove(temporary)
        raise InputError(f"cannot write {current}: {_reason(exc)}: {REMEDY}") from None
    return [path for _, path in written]


def _write_temporary(path: Path, content: str | bytes) -> Path:
    data = content.encode("utf-8") if isinstance(content, str) else content
    if path.suffix == ".gz":
        data = gzip.compress(data, mtime=0)
    temporary = _create_temporary(path.parent if str(path.parent) else Path("."), path.name)
    try:
        with open(temporary, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
    except BaseException:
        _remove(temporary)
        raise
    return temporary


def _create_temporary(folder: Path, name: str = "magcal") -> Path:
    """A new empty file created with mode 0666 less the umask (what open() gives)."""
    temporary = folder / f".{name}.{secrets.token_hex(4)}.tmp"
    os.close(os.open(temporary, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o666))
    return temporary


def _remove(path: Path) -> None:
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass


def _reason(exc: OSError) -> str:
    if exc.errno == errno.ENOSPC:
        return "the disk is full"
    if exc.errno == errno.EROFS:
        return "the file system is read-only"
    if exc.errno in (errno.EACCES, errno.EPERM):
        return "no permission to write there"
    return exc.strerror or str(exc)
