"""What every importer shares: the import result, incomplete rows, and output paths.

An importer turns a vendor file into a :class:`~magcal.recording.Recording` that the
recording contract accepts (CONTRACTS.md section 2) and says what it had to do on the way
(:class:`ImportResult`). Rows with a missing (NaN or empty) time, gyroscope or accelerometer
cell, or with one or two of the three magnetometer cells missing, are **dropped and counted**
(``# incomplete_rows_dropped:``); rows with all three magnetometer cells empty are kept with an
empty field (a magnetometer sampled more slowly than the gyroscope, CONTRACTS 2: the recording
then states ``# mag_rate_hz:``); the remaining sampling must still pass the same
regularity check that :func:`~magcal.recording.load_recording` applies, so an imported file
always loads. Nothing is written before every input has been read.
"""

from __future__ import annotations

import gzip
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..outputs import check_writable
from ..recording import Recording, check_regular_sampling

RECORDING_SUFFIXES = (".csv", ".csv.gz")


@dataclass
class ImportResult:
    """One imported recording and what happened to the source on the way."""

    source: Path
    recording: Recording
    dropped_samples: int | None = None  # counter gaps: samples the unit sent that never arrived
    incomplete_rows: int = 0            # rows dropped for a missing sensor value
    notes: list[str] = field(default_factory=list)
    name: str | None = None             # the output's stem (else the unit id or the file's)

    def describe(self) -> str:
        rec = self.recording
        parts = [f"{len(rec)} samples, {rec.duration:.2f} s at {rec.rate_hz:.4g} Hz"]
        if self.dropped_samples is not None:
            parts.append(f"{self.dropped_samples} dropped (counter gaps)")
        parts.append(f"{self.incomplete_rows} incomplete rows removed")
        return ", ".join(parts) + "".join(f"; {note}" for note in self.notes)


def read_lines(path: Path, hint: str) -> list[str]:
    """The text lines of an export (``.gz`` too): UTF-8 with or without a byte-order mark
    (Windows tools write one), else Latin-1, which vendor tools on Windows also write."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path} does not exist: check the path")
    try:
        data = gzip.open(path).read() if path.suffix == ".gz" else path.read_bytes()
    except (OSError, EOFError) as exc:
        raise InputError(f"cannot read {path} ({getattr(exc, 'strerror', None) or exc}): "
                         f"{hint}") from None
    if b"\0" in data[:4096]:
        raise InputError(f"{path} is not a text file: {hint}")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = data.decode("latin-1")
    return text.splitlines()


def clean_meta(meta: dict) -> dict[str, str]:
    """Metadata values on one line each (a ``# key: value`` line cannot hold a newline)."""
    return {str(k).strip(): " ".join(str(v).split()) for k, v in meta.items()
            if v is not None and str(v).strip()}


def kept_rows(time: np.ndarray, gyr: np.ndarray, acc: np.ndarray,
              mag: np.ndarray) -> np.ndarray:
    """Rows an importer keeps: time, gyroscope and accelerometer finite, and the field either
    finite or absent in all three cells (a lower-rate magnetometer's row, CONTRACTS 2)."""
    no_field = ~np.isfinite(mag).any(axis=1)
    return finite_rows([time, gyr, acc]) & (finite_rows([mag]) | no_field)


def field_meta(recording: Recording, name: str, remedy: str) -> dict[str, str]:
    """``mag_rate_hz`` for a recording with rows without a field; refused with none at all."""
    has_field = recording.has_field
    if not has_field.any():
        raise InputError(f"{name}: the magnetometer columns hold no number: {remedy}")
    if has_field.all():
        return {}
    field_times = recording.time[has_field]
    rate = 1.0 / float(np.median(np.diff(field_times))) if len(field_times) > 1 else 0.0
    return {"mag_rate_hz": f"{rate:.6g}"}


def steady_rate_hz(time: np.ndarray) -> float:
    """The sampling rate from the mean of the regular steps (within 10 % of the median): exact
    for time stamps rounded to a clock tick (APDM's microseconds at 128 Hz), unlike 1/median."""
    steps = np.diff(time)
    median = float(np.median(steps))
    return 1.0 / float(np.mean(steps[np.abs(steps - median) <= 0.1 * median]))


def finite_rows(blocks: list[np.ndarray]) -> np.ndarray:
    """Mask of the rows where every block (N,) or (N, k) is finite."""
    mask = np.ones(len(blocks[0]), dtype=bool)
    for block in blocks:
        values = np.asarray(block, dtype=float).reshape(len(block), -1)
        mask &= np.isfinite(values).all(axis=1)
    return mask


def checked_recording(recording: Recording, name: str, dropped_rows: int,
                      lines: np.ndarray) -> Recording:
    """Refuse what :func:`load_recording` would refuse, with the import's own wording.

    ``lines`` holds the source file's line number of every remaining row.
    """
    if len(recording) < 2:
        raise InputError(f"{name}: {len(recording)} complete samples remain after removing "
                         f"{dropped_rows} rows with missing values: nothing to import")
    steps = np.diff(recording.time)
    if (steps <= 0).any():
        row = int(np.argmax(steps <= 0)) + 1
        raise InputError(f"{name}, line {lines[row]}: time does not increase "
                         f"({recording.time[row - 1]:.6g} s then {recording.time[row]:.6g} s): "
                         "repeated or unsorted samples; export the file again or sort it")
    try:
        check_regular_sampling(recording.time, name)
    except InputError as exc:
        hint = f" ({dropped_rows} incomplete rows were removed)" if dropped_rows else ""
        raise InputError(f"{exc}{hint}") from None
    return recording


def numeric_table(rows: list[tuple[int, list[str]]], indices: list[int], name: str,
                  decimal_comma: bool = False) -> np.ndarray:
    """The cells ``indices`` of each ``(line number, cells)`` row as floats.

    Empty and missing cells (a short row) become NaN, as do ``NaN`` cells; anything else that
    is not a number is refused, naming the line and the column.
    """
    table = np.full((len(rows), len(indices)), np.nan)
    for r, (number, cells) in enumerate(rows):
        for c, index in enumerate(indices):
            cell = cells[index].strip() if index < len(cells) else ""
            if not cell:
                continue
            try:
                table[r, c] = float(cell.replace(",", ".") if decimal_comma else cell)
            except ValueError:
                raise InputError(f"{name}, line {number}, column {index + 1}: '{cell}' is not "
                                 "a number") from None
    return table


def is_recording_path(path: Path) -> bool:
    return path.name.lower().endswith(RECORDING_SUFFIXES)


def check_output_folder(path: Path) -> None:
    """A folder output: existing and writable, or creatable (its parent is writable)."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise InputError(f"output {path} exists and is not a folder: name a folder for the "
                         "recordings")
    if path.is_dir():
        check_writable(path / "recording.csv", "recordings")
    else:
        check_writable(path, "output folder")
