"""Xsens MT Manager ASCII exports (``.txt``) to the recording contract (CONTRACTS.md 6).

The export, as MT Manager 2019-2022 writes it: ``//`` comment lines (``// Update Rate:
100.0Hz``, ``//  DeviceId: 00B421AF``, ``//  ProductCode: MTW2-3A7G6``...), then a header row,
then one row per packet, delimited by tab, comma, semicolon or space (MT Manager's choice;
detected from the header row; an empty cell stays empty, so a space-delimited row has runs of
spaces). Columns used:

- ``Acc_X/Y/Z`` (m/s^2) and ``Gyr_X/Y/Z`` (rad/s), sensor frame, kept as they are;
- ``Mag_X/Y/Z`` (arbitrary units, about 1 = the local field), kept raw, ``mag_unit: a.u.``;
- time, the first of: ``SampleTimeFine`` when it holds numbers (the unit's clock in ticks of
  100 us, a 32-bit counter, unwrapped); else ``PacketCounter`` (16-bit, unwrapped) divided by
  the update rate, from the ``// Update Rate:`` line or ``--rate HZ``; else the row number
  divided by ``--rate HZ``. ``PacketCounter`` gaps (modulo 2^16) are packets that never
  reached the file, counted as ``dropped_samples``;
- ``Quat_q0..q3`` and ``Roll/Pitch/Yaw``, when exported, are the unit's own fusion, kept as
  the extra columns ``xsens_qw..qz`` and ``xsens_*_deg`` (never as a reference: they are not
  ground truth).

Time origin: ``time_s = 0`` at the first sample of the file, except for a multi-sensor take
(files ``<take>-<nnn>_<DeviceId>.txt`` imported together), whose files share one origin, the
earliest first count of the take's clock (``SampleTimeFine``, or ``PacketCounter``): the units'
clocks are synchronised by the Awinda master, and a common origin keeps them so (``posture
--format opensense`` relies on it). Incomplete rows follow :mod:`magcal.formats.common` (an
MTi's lower-rate field leaves the ``Mag`` cells empty: kept, empty field). The DeviceId (from
the comment lines, else the file name's ``_<8 hex digits>`` ending) becomes ``unit_id``;
``model`` is written only when the comment lines name the product, never guessed.

Every refusal names what the file lacks and what to tick in MT Manager's export (see
:data:`SENSOR_BLOCKS`, :data:`TICK_TIME`).
"""

from __future__ import annotations

import math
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
    field_meta,
    kept_rows,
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
#: Each sensor's columns, what they are, and what to tick under Calibrated Data in MT
#: Manager's export (File > Export, ASCII).
SENSOR_BLOCKS = ((MAG, "magnetometer", "Magnetic Field"), (GYR, "gyroscope", "Rate of Turn"),
                 (ACC, "accelerometer", "Acceleration"))
TICK_MAG = "tick Magnetic Field under Calibrated Data in MT Manager's Export"
TICK_TIME = "tick Sample Time Fine and Packet Counter under Timestamp in MT Manager's Export"
TICK_S = 1e-4
FINE_TIME_WRAP = 2 ** 32
COUNTER_WRAP = 2 ** 16
ROW_WRAP = 2 ** 62  # row numbers never wrap
#: ``<take>-000_<DeviceId>`` (MT Manager's name for one sensor's file of a take).
TAKE_FILE = re.compile(r"^(?P<take>.+)-(?P<index>\d+)_(?P<device>[0-9A-Fa-f]{8})$")
DEVICE_IN_NAME = re.compile(r"_(?P<device>[0-9A-Fa-f]{8})$")
DECIMAL_COMMA = re.compile(r"^[-+]?\d+,\d+([eE][-+]?\d+)?$")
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
    delimiter: str = "\t"
    decimal_comma: bool = False

    def comment(self, keys: set[str]) -> str | None:
        for key, value in self.comments.items():
            if re.sub(r"[\s_]", "", key).lower() in keys and value:
                return value
        return None

    @property
    def stem(self) -> str:
        return self.path.name.split(".")[0]

    @property
    def take(self) -> str | None:
        match = TAKE_FILE.match(self.stem)
        return match["take"] if match else None

    @property
    def device_id(self) -> str | None:
        found = self.comment(DEVICE_KEYS)
        if found:
            return found.split()[0]
        match = DEVICE_IN_NAME.search(self.stem)
        return match["device"] if match else None

    @property
    def header_rate_hz(self) -> float | None:
        text = self.comment(RATE_KEYS)
        number = re.search(r"\d+(\.\d*)?", text or "")
        return float(number.group()) if number and float(number.group()) > 0 else None

    def has(self, names) -> bool:
        return all(c in self.columns for c in names)

    def table(self, names) -> np.ndarray:
        return numeric_table(self.rows, [self.columns[c] for c in names], str(self.path),
                             self.decimal_comma)


@dataclass(frozen=True)
class Clock:
    """Where an export's time comes from: raw counts per row (NaN: none), their wrap, and
    the seconds per count."""

    counts: np.ndarray
    wrap: int
    seconds: float
    source: str     # FINE_TIME, COUNTER or "rows"
    describe: str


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
    header = lines[index].rstrip("\r\n")
    delimiter = header_delimiter(header)
    columns = {name.strip(): i for i, name in enumerate(header.split(delimiter))
               if name.strip()}
    _require_columns(path, columns)
    rows = [(number, line.rstrip("\r\n").split(delimiter))
            for number, line in enumerate(lines[index + 1:], index + 2) if line.strip()]
    if not rows:
        raise InputError(f"{path} has a header but no samples: export the recording again")
    decimal_comma = delimiter != "," and any(
        DECIMAL_COMMA.match(cell.strip()) for _, cells in rows[:20] for cell in cells)
    return XsensExport(path, comments, columns, rows, delimiter, decimal_comma)


def header_delimiter(header: str) -> str:
    """MT Manager's delimiter: tab, semicolon, comma, else space (column names hold none)."""
    return next((sep for sep in ("\t", ";", ",") if sep in header), " ")


def _require_columns(path: Path, columns: dict[str, int]) -> None:
    """Refuse an export that lacks a sensor, naming its columns and what to tick."""
    known = {COUNTER, FINE_TIME, *ACC, *GYR, *MAG}
    if not known & set(columns):
        raise InputError(f"{path} is not an MT Manager export: its header names none of "
                         f"{COUNTER}, {FINE_TIME}, Acc_X, Gyr_X, Mag_X (export it from MT "
                         "Manager as ASCII, or use --from columns --map for other files)")
    lacking = [(what, names, tick) for names, what, tick in SENSOR_BLOCKS
               if not all(c in columns for c in names)]
    if not lacking:
        return
    names = ", ".join(_block_name(names, columns) for _, names, _ in lacking)
    whats = " or ".join(what for what, _, _ in lacking)
    ticks = " and ".join(tick for _, _, tick in lacking)
    raise InputError(f"{path} cannot be calibrated: no {whats} columns ({names}): in MT "
                     f"Manager's Export, tick {ticks} under Calibrated Data and export again")


def _block_name(names: tuple[str, ...], columns: dict[str, int]) -> str:
    missing = [c for c in names if c not in columns]
    if len(missing) == 3:
        return f"{names[0][:-2]}_X/Y/Z"
    return ", ".join(missing)


def read_xsens(paths, rate_hz: float | None = None) -> list[ImportResult]:
    """Import MT Manager exports; the files of one take share their time origin.

    ``rate_hz`` (``--rate``): the update rate for exports whose time column is empty and
    which state no ``// Update Rate:``.
    """
    if rate_hz is not None and not (math.isfinite(rate_hz) and rate_hz > 0):
        raise InputError(f"--rate {rate_hz:g}: give the update rate in Hz, a positive number")
    exports = [parse_export(p) for p in paths]
    clocks = [export_clock(export, rate_hz) for export in exports]
    origins = _take_origins(exports, clocks)
    return [_import(export, clock, origins.get((export.take, clock.source)))
            for export, clock in zip(exports, clocks, strict=True)]


def export_clock(export: XsensExport, rate_hz: float | None) -> Clock:
    """SampleTimeFine when it holds numbers, else PacketCounter at the update rate, else the
    row number at ``--rate``; refused naming what is missing."""
    name = str(export.path)
    if FINE_TIME in export.columns:
        ticks = export.table([FINE_TIME])[:, 0]
        if np.isfinite(ticks).any():
            return Clock(ticks, FINE_TIME_WRAP, TICK_S, FINE_TIME,
                         f"{FINE_TIME} (100 us ticks, unwrapped)")
    rate = _update_rate(export, rate_hz)
    if COUNTER in export.columns and rate:
        return Clock(export.table([COUNTER])[:, 0], COUNTER_WRAP, 1.0 / rate, COUNTER,
                     f"{COUNTER} / update rate {rate:g} Hz")
    if rate and COUNTER not in export.columns:
        return Clock(np.arange(len(export.rows), dtype=float), ROW_WRAP, 1.0 / rate, "rows",
                     f"row number / update rate {rate:g} Hz (no time column)")
    state = "is empty" if FINE_TIME in export.columns else "is not exported"
    if COUNTER in export.columns:
        raise InputError(f"{name}: {FINE_TIME} {state} and the file states no update rate "
                         f"(no '// Update Rate:' line), so {COUNTER} cannot be timed: give the "
                         f"rate it was recorded at with --rate HZ, or {TICK_TIME}")
    raise InputError(f"{name} has no time columns ({FINE_TIME}, {COUNTER}) and states no "
                     f"update rate: give --rate HZ, or {TICK_TIME}")


def _update_rate(export: XsensExport, rate_hz: float | None) -> float | None:
    """The file's ``// Update Rate:``, or ``--rate``; both given must agree."""
    stated = export.header_rate_hz
    if stated and rate_hz and abs(stated - rate_hz) > RATE_AGREEMENT * stated:
        raise InputError(f"{export.path}: --rate {rate_hz:g} Hz but the file's update rate is "
                         f"{stated:g} Hz: drop --rate (the file's line is used)")
    return stated or rate_hz


def _take_origins(exports: list[XsensExport],
                  clocks: list[Clock]) -> dict[tuple[str, str], int]:
    """For each take with two or more files on one kind of clock: the earliest first count."""
    firsts: dict[tuple[str, str], list[tuple[int, int]]] = {}
    for export, clock in zip(exports, clocks, strict=True):
        valid = clock.counts[np.isfinite(clock.counts)]
        if export.take and clock.source != "rows" and len(valid):
            firsts.setdefault((export.take, clock.source), []).append((int(valid[0]),
                                                                       clock.wrap))
    origins = {}
    for key, starts in firsts.items():
        if len(starts) > 1:  # signed modular offsets from the first file: robust to a wrap
            (first, wrap), offsets = starts[0], [_signed(t - starts[0][0], w) for t, w in starts]
            origins[key] = (first + min(offsets)) % wrap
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


def _time_column(clock: Clock, origin: int | None) -> tuple[np.ndarray, str]:
    """``time_s`` per row (NaN where the clock's cell is missing) and how it was made."""
    valid = np.isfinite(clock.counts)
    first = int(clock.counts[valid][0])
    start = 0 if origin is None else (first - origin) % clock.wrap
    time = np.full(len(clock.counts), np.nan)
    time[valid] = unwrap_counter(clock.counts[valid], clock.wrap, start) * clock.seconds
    if clock.source == "rows":
        return time, clock.describe
    return time, f"{clock.describe}, origin count {(first - start) % clock.wrap}"


def _import(export: XsensExport, clock: Clock, origin: int | None) -> ImportResult:
    name = str(export.path)
    if not np.isfinite(clock.counts).any():
        raise InputError(f"{name}: the {clock.source} column holds no number: {TICK_TIME}")
    time, time_base = _time_column(clock, origin)
    acc, gyr, mag = export.table(ACC), export.table(GYR), export.table(MAG)
    vendor = {out: export.table(names) for names, out in VENDOR_COLUMNS.items()
              if export.has(names)}
    keep = kept_rows(time, gyr, acc, mag)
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
    field = field_meta(recording, name, TICK_MAG)
    notes = []
    rate = _rate_hz(export, recording, notes)
    if repeats:
        notes.append(f"{repeats} repeated packet counter values")
    if field:
        notes.append(f"magnetometer at {field['mag_rate_hz']} Hz (rows without a field kept)")
    recording.meta = clean_meta({
        "unit_id": export.device_id, "model": _model(export), "mag_unit": "a.u.",
        "rate_hz": f"{rate:.6g}", **field,
        "source": f"MT Manager ASCII export {export.path.name}",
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
