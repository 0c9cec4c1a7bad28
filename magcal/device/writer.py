"""Streaming recording writer: samples reach the disk as they arrive.

The file is the recording contract's CSV (CONTRACTS.md section 2) with the recorder's metadata
as leading ``# key: value`` comment lines (which :func:`magcal.recording.load_recording` keeps
in ``Recording.meta``). Error counts are only known at the end, so they live in a side file
``REC.csv.meta.json``, rewritten atomically at every flush and at close.

The header's ``# dropped_samples:`` line (samples the unit sent that never arrived) is written
padded and rewritten in place at every flush, so it holds the count so far (a crash
leaves the count at the last flush).

Rows are written whole with one unbuffered ``write`` per flush, at least once a second: a
crash or an unplugged cable leaves a recording that loads, holding everything flushed.
"""

from __future__ import annotations

import io
import json
import os
import time
from pathlib import Path

import numpy as np

from .. import __version__, outputs
from ..errors import InputError
from ..recording import SENSOR_COLUMNS, blank_missing_field, csv_header, write_atomic
from ..serialise import utc_now

FLUSH_INTERVAL_S = 0.5
_FORMAT = ["%.6f"] + ["%.10g"] * 9  # time to the microsecond, sensors at full precision
COUNT_WIDTH = 20  # room for the dropped-samples count, rewritten in place


def check_writable(path: str | Path) -> None:
    """InputError unless a recording can be streamed to ``path`` (leaves no file behind)."""
    _refuse_gzip(Path(path))
    outputs.check_writable(path, "recording")


def _refuse_gzip(path: Path) -> None:
    if path.suffix == ".gz":
        raise InputError(f"{path}: recordings are streamed as plain CSV; record to "
                         f"{path.with_suffix('')} and compress it afterwards")


def meta_path_for(path: str | Path) -> Path:
    path = Path(path)
    return path.with_name(path.name + ".meta.json")


class RecordingWriter:
    """Append ``(n, 10)`` rows ``time_s, gyr, acc, mag``; call :meth:`tick` regularly.

    ``mag`` NaN on a row (a lower-rate magnetometer sent no field) is written as empty cells.

    Not thread-safe by itself: one thread writes (the acquisition's reader thread).
    """

    def __init__(self, path: str | Path, meta: dict[str, object],
                 flush_interval_s: float = FLUSH_INTERVAL_S):
        self.path = Path(path)
        _refuse_gzip(self.path)
        self.meta_path = meta_path_for(self.path)
        self.meta = {"source": "magcal record", "software": f"magcal {__version__}",
                     "started_utc": utc_now(), **meta}
        self.samples = 0
        self.first_time = self.last_time = float("nan")
        self.flush_interval_s = flush_interval_s
        self._pending: list[str] = []
        self._last_flush = time.monotonic()
        self.closed = False
        try:
            self._file = open(self.path, "wb", buffering=0)
        except OSError as exc:
            raise InputError(f"cannot write {self.path} ({exc.strerror or exc}): "
                             "choose a writable output path") from None
        header = csv_header({**self.meta, "errors": f"see {self.meta_path.name}",
                             "dropped_samples": f"{0:<{COUNT_WIDTH}}"}, SENSOR_COLUMNS).encode()
        self._dropped_at = header.index(b"# dropped_samples: ") + len(b"# dropped_samples: ")
        self._dropped = 0
        self._file.write(header)
        self._write_side_file({})

    def write(self, rows: np.ndarray) -> None:
        if not len(rows):
            return
        text = io.StringIO()
        np.savetxt(text, rows[:, :10], delimiter=",", fmt=_FORMAT)
        self._pending.append(blank_missing_field(text.getvalue()))
        if not self.samples:
            self.first_time = float(rows[0, 0])
        self.samples += len(rows)
        self.last_time = float(rows[-1, 0])

    @property
    def flush_due(self) -> bool:
        return time.monotonic() - self._last_flush >= self.flush_interval_s

    def tick(self, status: dict) -> None:
        """Flush when the flush interval has passed; ``status`` goes into the side file."""
        if time.monotonic() - self._last_flush >= self.flush_interval_s:
            self.flush(status)

    def flush(self, status: dict, ended: str | None = None) -> None:
        if self._pending:
            self._file.write("".join(self._pending).encode())
            self._pending.clear()
            os.fsync(self._file.fileno())
        dropped = int(status.get("dropped", self._dropped))
        if dropped != self._dropped:
            self._file.seek(self._dropped_at)
            self._file.write(f"{dropped:<{COUNT_WIDTH}}".encode())
            self._file.seek(0, os.SEEK_END)
            self._dropped = dropped
        self._write_side_file(status, ended)
        self._last_flush = time.monotonic()

    def close(self, status: dict, ended: str) -> None:
        """Final flush; ``ended`` says why (``"stopped"``, ``"disconnected: ..."``)."""
        if self.closed:
            return
        self.flush(status, ended)
        self._file.close()
        self.closed = True

    def discard(self) -> None:
        """Close and delete the recording and its side file (nothing worth keeping)."""
        if not self.closed:
            self._file.close()
            self.closed = True
        for path in (self.path, self.meta_path):
            path.unlink(missing_ok=True)

    def _write_side_file(self, status: dict, ended: str | None = None) -> None:
        """``ended`` stays null while recording: a null after the fact means a crash."""
        duration = self.last_time - self.first_time if self.samples > 1 else 0.0
        measured = (self.samples - 1) / duration if duration > 0 else None
        side = {"format": "magcal-recording-meta", "recording": self.path.name, **self.meta,
                "nominal_rate_hz": self.meta.get("rate_hz"),
                "rate_hz": round(measured, 3) if measured else self.meta.get("rate_hz"),
                "samples": self.samples, "duration_s": round(duration, 6),
                "updated_utc": utc_now(), "ended": ended, "acquisition": status}
        write_atomic(self.meta_path, json.dumps(side, indent=1) + "\n")
