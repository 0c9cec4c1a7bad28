"""Xsens MT Manager ASCII exports (``.txt``) to the recording contract (CONTRACTS.md 6).

The export: ``//`` comment lines (``// Update Rate: 100.0Hz``, ``// DeviceId: 00B421AF``...),
then a tab-separated header row, then one tab-separated row per packet. Columns used:

- ``Acc_X/Y/Z`` (m/s^2) and ``Gyr_X/Y/Z`` (rad/s), sensor frame, kept as they are;
- ``Mag_X/Y/Z`` (arbitrary units, about 1 = the local field), kept raw, ``mag_unit: a.u.``;
- ``SampleTimeFine``: the unit's clock in ticks of 100 us, a 32-bit counter that wraps every
  4.97 days; unwrapped (each step taken modulo 2^32) into ``time_s``;
- ``PacketCounter``: a 16-bit counter; its gaps (modulo 2^16) are the packets that never
  reached the file, counted as ``dropped_samples``. Without ``SampleTimeFine`` it becomes the
  time base together with the header's update rate;
- ``Quat_q0..q3`` and ``Roll/Pitch/Yaw``, when exported, are the unit's own fusion, kept as
  the extra columns ``xsens_qw..qz`` and ``xsens_*_deg`` (never as a reference: they are not
  ground truth).

Time origin: ``time_s = 0`` at the first sample of the file, except for a multi-sensor take
(files ``<take>-<nnn>_<DeviceId>.txt`` imported together), whose files share one origin, the
earliest first ``SampleTimeFine`` of the take: the units' clocks are synchronised by the
Awinda master, and a common origin keeps them so (``posture --format opensense`` relies on
it). Rows with a NaN or empty cell in a column the contract needs are dropped and counted
(see :mod:`magcal.formats.common`). The DeviceId (from the comment lines, else from the
file name) becomes ``unit_id``; ``model`` is written only when the comment lines name the
product, never guessed.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..recording import Recording
from .common import (
    ImportResult,
    checked_recording,
    clean_meta,
    finite_rows,
    numeric_table,
    read_lines,
)

ACC = ("Acc_X", "Acc_Y", "Acc_Z")
GYR = ("Gyr_X", "Gyr_Y", "Gyr_Z")
MAG = ("Mag_X", "Mag_Y", "Mag_Z")
QUAT = ("Quat_q0", "Quat_q1", "Quat_q2", "Quat_q3")
EULER = ("Roll", "Pitch", "Yaw")
COUNTER, FINE_TIME = "PacketCounter", "SampleTimeFine"
VENDOR_COLUMNS = {QUAT: ("xsens_qw", "xsens_qx", "xsens_qy", "xsens_qz"),
                  EULER: ("xsens_roll_deg", "xsens_pitch_deg", "xsens_yaw_deg")}
TICK_S = 1e-4
FINE_TIME_WRAP = 2 ** 32
COUNTER_WRAP = 2 ** 16
#: ``<take>-000_<DeviceId>`` (MT Manager's name for one sensor's file of a take).
TAKE_FILE = re.compile(r"^(?P<take>.+)-(?P<index>\d+)_(?P<device>[0-9A-Fa-f]{8})$")
RATE_KEYS = {"updaterate", "samplerate", "samplingrate", "outputrate"}
DEVICE_KEYS = {"deviceid", "device"}
MODEL_KEYS = {"productcode", "devicetype", "producttype"}
#: The header rate is used when it agrees with the time column to this fraction.
RATE_AGREEMENT = 0.01


@dataclass
class XsensExport:
    """An MT Manager export, parsed but not yet turned into a recording."""

    path: Path
    comments: dict[str, str]
    columns: dict[str, int]
    rows: list[tuple[int, list[str]]] = field(repr=False)

    def comment(self, keys: set[str]) -> str | None:
        for key, value in self.comments.items():
            if re.sub(r"[\s_]", "", key).lower() in keys and value:
                return value
        return None

    @property
    def take_match(self):
        return TAKE_FILE.match(self.path.name.split(".")[0])

    @property
    def take(self) -> str | None:
        return self.take_match["take"] if self.take_match else None

    @property
    def device_id(self) -> str | None:
        found = self.comment(DEVICE_KEYS)
        if found:
            return found.split()[0]
        return self.take_match["device"] if self.take_match else None

    @property
    def header_rate_hz(self) -> float | None:
        text = self.comment(RATE_KEYS)
        number = re.search(r"\d+(\.\d*)?", text or "")
        return float(number.group()) if number and float(number.group()) > 0 else None

    def table(self, names) -> np.ndarray:
        return numeric_table(self.rows, [self.columns[c] for c in names], str(self.path))


def parse_export(path: str | Path) -> XsensExport:
    """Comment lines, header and rows; one :class:`InputError` line if it is not an export."""
    path = Path(path)
    lines = read_lines(path, "export it from MT Manager as ASCII (.txt)")
    comments: dict[str, str] = {}
    index = 0
    while index < len(lines) and (lines[index].startswith("//") or not lines[index].strip()):
        key, sep, value = lines[index][2:].partition(":")
        if sep:
            comments[key.strip()] = value.strip()
        index += 1
    if index >= len(lines):
        raise InputError(f"{path} is not an MT Manager export: no header row after the '//' "
                         "comment lines")
    header = [c.strip() for c in lines[index].rstrip("\r\n").split("\t")]
    columns = {name: i for i, name in enumerate(header) if name}
    _require_columns(path, columns, lines[index])
    rows = [(number, line.split("\t")) for number, line in enumerate(lines[index + 1:], index + 2)
            if line.strip()]
    if not rows:
        raise InputError(f"{path} has a header but no samples: export the recording again")
    return XsensExport(path, comments, columns, rows)


def _require_columns(path: Path, columns: dict[str, int], header: str) -> None:
    missing = [c for c in (*ACC, *GYR, *MAG) if c not in columns]
    if FINE_TIME not in columns and COUNTER not in columns:
        missing.append(f"{FINE_TIME} (or {COUNTER})")
    if not missing:
        return
    if len(columns) <= 1 and any(sep in header for sep in ",;"):
        raise InputError(f"{path} is not an MT Manager export: no tab-separated header with "
                         "Acc_X, Gyr_X, Mag_X, SampleTimeFine (this header row is not "
                         "tab-separated: for other delimited files use --from columns --map)")
    raise InputError(f"{path} is not an MT Manager export: missing column(s) "
                     f"{', '.join(missing)} in the tab-separated header (export Acc, Gyr, Mag "
                     "and SampleTimeFine in MT Manager, or use --from columns --map)")


def read_xsens(paths) -> list[ImportResult]:
    """Import MT Manager exports; the files of one take share their time origin."""
    exports = [parse_export(p) for p in paths]
    origins = _take_origins(exports)
    return [_import(export, origins.get(export.take)) for export in exports]


def _first_tick(export: XsensExport) -> int | None:
    if FINE_TIME not in export.columns:
        return None
    ticks = export.table([FINE_TIME])[:, 0]
    ticks = ticks[np.isfinite(ticks)]
    return int(ticks[0]) if len(ticks) else None


def _take_origins(exports: list[XsensExport]) -> dict[str, int]:
    """For each take with two or more files: the earliest first ``SampleTimeFine`` tick."""
    firsts: dict[str, list[int]] = {}
    for export in exports:
        tick = _first_tick(export)
        if export.take and tick is not None:
            firsts.setdefault(export.take, []).append(tick)
    origins = {}
    for take, ticks in firsts.items():
        if len(ticks) > 1:  # signed modular offsets from the first file: robust to a wrap
            offsets = [_signed(t - ticks[0], FINE_TIME_WRAP) for t in ticks]
            origins[take] = (ticks[0] + min(offsets)) % FINE_TIME_WRAP
    return origins


def _signed(step: int, wrap: int) -> int:
    return (step + wrap // 2) % wrap - wrap // 2


def unwrap_counter(values: np.ndarray, wrap: int, start: float = 0.0) -> np.ndarray:
    """Cumulative count of a wrapping counter (each step taken modulo ``wrap``), from start."""
    steps = np.mod(np.diff(values.astype(np.int64)), wrap)
    return start + np.concatenate([[0], np.cumsum(steps)]).astype(float)


def counter_gaps(counter: np.ndarray) -> tuple[int, int]:
    """(missing packets, repeated packets) in a 16-bit ``PacketCounter`` column."""
    counter = counter[np.isfinite(counter)]
    steps = np.mod(np.diff(counter.astype(np.int64)), COUNTER_WRAP)
    return int(np.sum(steps[steps > 1] - 1)), int(np.sum(steps == 0))


def _time_column(export: XsensExport, origin: int | None) -> tuple[np.ndarray, str]:
    """``time_s`` per row (NaN where the time cell is missing) and how it was made."""
    name = str(export.path)
    if FINE_TIME in export.columns:
        ticks = export.table([FINE_TIME])[:, 0]
        valid = np.isfinite(ticks)
        if not valid.any():
            raise InputError(f"{name}: the {FINE_TIME} column holds no number")
        first = int(ticks[valid][0])
        start = 0 if origin is None else (first - origin) % FINE_TIME_WRAP
        time = np.full(len(ticks), np.nan)
        time[valid] = unwrap_counter(ticks[valid], FINE_TIME_WRAP, start) * TICK_S
        base = (f"{FINE_TIME} (100 us ticks, unwrapped), origin tick "
                f"{(first - start) % FINE_TIME_WRAP}")
        return time, base
    rate = export.header_rate_hz
    if rate is None:
        raise InputError(f"{name} has no {FINE_TIME} column and no '// Update Rate:' line: "
                         f"export {FINE_TIME} in MT Manager")
    counter = export.table([COUNTER])[:, 0]
    valid = np.isfinite(counter)
    time = np.full(len(counter), np.nan)
    time[valid] = unwrap_counter(counter[valid], COUNTER_WRAP) / rate
    return time, f"{COUNTER} / update rate {rate:g} Hz"


def _import(export: XsensExport, origin: int | None) -> ImportResult:
    name = str(export.path)
    time, time_base = _time_column(export, origin)
    acc, gyr, mag = export.table(ACC), export.table(GYR), export.table(MAG)
    vendor = {out: export.table(names) for names, out in VENDOR_COLUMNS.items()
              if all(c in export.columns for c in names)}
    keep = finite_rows([time, acc, gyr, mag])
    dropped_rows = int(np.sum(~keep))
    extra = {column: block[keep, i] for out, block in vendor.items()
             for i, column in enumerate(out)}
    gaps = repeats = None
    if COUNTER in export.columns:
        counter = export.table([COUNTER])[:, 0]
        gaps, repeats = counter_gaps(counter)
        extra["packet_counter"] = counter[keep]
    recording = Recording(time[keep], gyr[keep], acc[keep], mag[keep], extra=extra,
                          source=export.path)
    lines = np.array([number for number, _ in export.rows])[keep]
    checked_recording(recording, name, dropped_rows, lines)
    notes = []
    rate = _rate_hz(export, recording, notes)
    if repeats:
        notes.append(f"{repeats} repeated packet counter values")
    recording.meta = clean_meta({
        "unit_id": export.device_id, "model": _model(export), "mag_unit": "a.u.",
        "rate_hz": f"{rate:.6g}", "source": f"MT Manager ASCII export {export.path.name}",
        "time_base": time_base, "dropped_samples": gaps,
        "incomplete_rows_dropped": dropped_rows})
    return ImportResult(export.path, recording, gaps, dropped_rows, notes)


def _rate_hz(export: XsensExport, recording: Recording, notes: list[str]) -> float:
    measured = recording.rate_hz
    nominal = export.header_rate_hz
    if nominal is None:
        return measured
    if abs(nominal - measured) <= RATE_AGREEMENT * measured:
        return nominal
    notes.append(f"header says {nominal:g} Hz but samples are {measured:.4g} Hz apart "
                 "(median); rate_hz is the measured one")
    return measured


def _model(export: XsensExport) -> str | None:
    product = export.comment(MODEL_KEYS)
    if not product:
        return None
    return product if product.lower().startswith("xsens") else f"Xsens {product}"
