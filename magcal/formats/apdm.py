"""APDM (Opal sensors) CSV exports to recordings, one per sensor (CONTRACTS.md 6).

Both layouts APDM's software writes, as OpenSim's APDMDataReader reads them:

- ``Format=7``: a first row ``Format=7,<id>,,,<label>,...`` with one ``<id>,,,<label>`` per
  sensor, a second row naming each sensor's blocks (``Accelerometer``, ``Gyroscope``,
  ``Magnetometer``, ``Barometer``, ``Orientation``), a third their axes (``X,Y,Z``; ``S,X,Y,Z``
  for the orientation quaternion); then one row per sample, ``Time`` first, in microseconds
  (an epoch time stamp). A sensor's block starts at its id's column.
- the labelled layout: ``Test Name:,<name>``, ``Sample Rate:,<Hz>,Hz``, a header ``Time,
  <label>/Acceleration/X,...,<label>/Angular Velocity/X,...,<label>/Magnetic Field/X,...``
  (``<label>/Orientation/Scalar,X,Y,Z`` and others optional) and a units row (``s``,
  ``m/s^2``, ``rad/s``, ``uT``); no sensor id.

Units m/s^2, rad/s, uT (the labelled layout's units row is read and converted where it says
otherwise; the magnetometer stays raw with its unit). Time starts at 0 at the file's first
row, shared by every sensor of the file (one take, one clock; the first time stamp is kept as
``time_origin``). Each sensor becomes a recording named after its label, with ``# unit_id:``
(the id, else the label), ``# segment:`` (the label) and ``# mag_unit:``. APDM's own
orientation is kept as the extra columns ``apdm_qw..qz``, never as a reference. Incomplete
rows follow :mod:`magcal.formats.common`.
"""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..recording import Recording
from .columns import ACC_UNITS, GYR_UNITS, TIME_UNITS
from .common import (
    ImportResult,
    checked_recording,
    clean_meta,
    field_meta,
    kept_rows,
    numeric_table,
    read_lines,
    steady_rate_hz,
)

FORMAT7 = "Format=7"
#: Format=7 block names and the labelled layout's quantity names, per recording field.
FORMAT7_BLOCKS = {"acc": "Accelerometer", "gyr": "Gyroscope", "mag": "Magnetometer",
                  "quat": "Orientation"}
LABELLED_BLOCKS = {"acc": ("Acceleration", "XYZ"), "gyr": ("Angular Velocity", "XYZ"),
                   "mag": ("Magnetic Field", "XYZ"),
                   "quat": ("Orientation", ("Scalar", "X", "Y", "Z"))}
WHAT = {"acc": "accelerometer", "gyr": "gyroscope", "mag": "magnetometer"}
QUAT_COLUMNS = ("apdm_qw", "apdm_qx", "apdm_qy", "apdm_qz")
DEFAULT_UNITS = {"time": "us", "acc": "m/s^2", "gyr": "rad/s", "mag": "uT"}
REMEDY = ("in APDM's export, include the accelerometer, gyroscope and magnetometer of every "
          "sensor")


@dataclass
class Sensor:
    """One sensor's columns in the file (indices per field), and what the file says of it."""

    label: str
    unit_id: str
    columns: dict[str, list[int]]
    units: dict[str, str]


@dataclass
class ApdmExport:
    path: Path
    layout: str                      # "Format=7" or "labelled"
    sensors: list[Sensor]
    rows: list[tuple[int, list[str]]]
    time_unit: str


def read_apdm(paths) -> list[ImportResult]:
    """Every sensor of every file, one :class:`ImportResult` each (all read before any write)."""
    return [result for path in paths for result in sensor_recordings(parse_apdm(path))]


def parse_apdm(path: str | Path) -> ApdmExport:
    path = Path(path)
    lines = read_lines(path, "export it from APDM's software as CSV")
    table = list(csv.reader(lines))
    if table and table[0] and table[0][0].strip() == FORMAT7:
        export = _format7(path, table)
    else:
        export = _labelled(path, table)
    if not export.rows:
        raise InputError(f"{path} has a header but no samples: export the recording again")
    return export


def _format7(path: Path, table: list[list[str]]) -> ApdmExport:
    if len(table) < 3:
        raise InputError(f"{path}: a Format=7 export has three header rows (sensors, blocks, "
                         "axes): this one is cut short; export it again")
    sensors_row, blocks_row = table[0], table[1]
    named = [(i, cell.strip()) for i, cell in enumerate(sensors_row) if i and cell.strip()]
    if not named or len(named) % 2:
        raise InputError(f"{path}: the Format=7 row names no '<id>,,,<label>' pairs: export "
                         "it again from APDM's software")
    starts = [i for i, _ in named[::2]] + [max(len(sensors_row), len(blocks_row))]
    sensors = []
    for (start, unit_id), (_, label), end in zip(named[::2], named[1::2], starts[1:],
                                                  strict=True):
        found = {cell.strip(): i for i, cell in enumerate(blocks_row[start:end], start)
                 if cell.strip()}
        columns = {key: list(range(found[name], found[name] + (4 if key == "quat" else 3)))
                   for key, name in FORMAT7_BLOCKS.items() if name in found}
        _require(path, label, columns, FORMAT7_BLOCKS)
        sensors.append(Sensor(label, unit_id, columns, dict(DEFAULT_UNITS)))
    rows = _rows(table, 3)
    return ApdmExport(path, FORMAT7, sensors, rows, "us")


def _labelled(path: Path, table: list[list[str]]) -> ApdmExport:
    header_at = next((n for n, row in enumerate(table) if row and row[0].strip() == "Time"
                      and any("/Acceleration/" in c for c in row)), None)
    if header_at is None:
        raise InputError(f"{path} is not an APDM export: neither a 'Format=7' first row nor a "
                         "'Time,<label>/Acceleration/X,...' header (export it as CSV from "
                         "APDM's software, or use --from columns --map for other files)")
    header = [c.strip() for c in table[header_at]]
    index = {name: i for i, name in enumerate(header) if name}
    has_units = header_at + 1 < len(table) and not _is_number(table[header_at + 1][0])
    units_row = table[header_at + 1] if has_units else []
    labels = list(dict.fromkeys(c.split("/")[0] for c in header if "/Acceleration/" in c))
    sensors = []
    for label in labels:
        columns = {}
        for key, (quantity, axes) in LABELLED_BLOCKS.items():
            names = [f"{label}/{quantity}/{axis}" for axis in axes]
            if all(n in index for n in names):
                columns[key] = [index[n] for n in names]
        _require(path, label, columns, {k: f"{label}/{q}/X..Z"
                                        for k, (q, _) in LABELLED_BLOCKS.items()})
        units = {key: _unit(units_row, columns[key][0]) or DEFAULT_UNITS[key] for key in WHAT}
        sensors.append(Sensor(label, label, columns, units))
    time_unit = _unit(units_row, 0) or "s"
    rows = _rows(table, header_at + 1 + has_units)
    return ApdmExport(path, "labelled", sensors, rows, time_unit)


def _require(path: Path, label: str, columns: dict[str, list[int]],
             names: dict[str, str]) -> None:
    """Refuse a sensor without accelerometer, gyroscope or magnetometer, naming its columns."""
    lacking = [k for k in WHAT if k not in columns]
    if lacking:
        raise InputError(f"{path}: sensor '{label}' has no {' or '.join(WHAT[k] for k in lacking)}"
                         f" columns ({', '.join(names[k] for k in lacking)}): {REMEDY}")


def _rows(table: list[list[str]], first: int) -> list[tuple[int, list[str]]]:
    return [(number, row) for number, row in enumerate(table[first:], first + 1)
            if any(c.strip() for c in row)]


def _unit(units_row: list[str], column: int) -> str | None:
    text = units_row[column].strip() if column < len(units_row) else ""
    return text.replace("µ", "u").replace("μ", "u") or None


def _is_number(text: str) -> bool:
    return bool(re.fullmatch(r"\s*[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?\s*", text))


def _scale(table: dict[str, float], unit: str, what: str, path: Path) -> float:
    if unit.lower() not in table:
        raise InputError(f"{path}: unknown {what} unit '{unit}' in the units row (known: "
                         f"{', '.join(table)})")
    return table[unit.lower()]


def sensor_recordings(export: ApdmExport) -> list[ImportResult]:
    """One recording per sensor, on the file's common time base."""
    name, path = str(export.path), export.path
    stamps = numeric_table(export.rows, [0], name)[:, 0]
    finite = stamps[np.isfinite(stamps)]
    if not len(finite):
        raise InputError(f"{name}: the Time column holds no number: export it again")
    origin = float(finite[0])
    time = (stamps - origin) * _scale(TIME_UNITS, export.time_unit, "time", path)
    results = []
    for sensor in export.sensors:
        block = {key: numeric_table(export.rows, cols, name) for key, cols in
                 sensor.columns.items()}
        gyr = block["gyr"] * _scale(GYR_UNITS, sensor.units["gyr"], "gyroscope", path)
        acc = block["acc"] * _scale(ACC_UNITS, sensor.units["acc"], "accelerometer", path)
        keep = kept_rows(time, gyr, acc, block["mag"])
        extra = ({c: block["quat"][keep, i] for i, c in enumerate(QUAT_COLUMNS)}
                 if "quat" in block else {})
        recording = Recording(time[keep], gyr[keep], acc[keep], block["mag"][keep],
                              extra=extra, source=path)
        where = f"{name} (sensor {sensor.label})"
        dropped = int(np.sum(~keep))
        checked_recording(recording, where, dropped,
                          np.array([n for n, _ in export.rows])[keep])
        recording.meta = clean_meta({
            "unit_id": sensor.unit_id, "segment": sensor.label, "mag_unit": sensor.units["mag"],
            "rate_hz": f"{steady_rate_hz(recording.time):.6g}",
            **field_meta(recording, where, REMEDY),
            "source": f"APDM {export.layout} export {path.name}, sensor {sensor.label}",
            "time_origin": f"{origin:.17g} {export.time_unit}",
            "incomplete_rows_dropped": dropped})
        results.append(ImportResult(path, recording, None, dropped, name=sensor.label))
    return results
