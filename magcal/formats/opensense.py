"""OpenSim OpenSense orientation files (``.sto``, CONTRACTS.md section 6).

Layout: the header lines ``DataRate=<Hz>``, ``DataType=Quaternion``, ``version=3``,
``OpenSimVersion=4.5``, ``endheader``; then a tab-separated table whose first column is
``time`` and each further column one sensor, named ``<segment>_imu`` (OpenSense's IMU placer
attaches a column to the model body whose name precedes ``_imu``), each cell a quaternion
``w,x,y,z``. A segment named in any words gets its label by the one rule of
:mod:`magcal.segments` (``left thigh`` -> ``femur_l_imu``).

Frames and convention, and why no conversion is applied here:

- Each cell is the sensor's orientation in the world frame, sensor -> world, Hamilton, scalar
  first: SimTK's ``Quaternion`` is ``w, x, y, z`` and OpenSense's ``IMUPlacer`` takes the
  file's rotation as the IMU frame's orientation in its world (it forms the IMU's offset
  on its body as the body's ground rotation transposed times the file's rotation, in
  ``OpenSim/Simulation/OpenSense/IMUPlacer.cpp`` of opensim-core). That is magcal's
  convention (CONTRACTS 1, body -> world, ``w, x, y, z``), written unchanged.
- The world frame is magcal's fusion frame, ENU relative to magnetic north, **z up**.
  OpenSim's ground is **y up**; OpenSense does not expect the file to be y up: the placer's
  ``sensor_to_opensim_rotations`` property ("space fixed Euler angles (XYZ order) from IMU
  space to OpenSim", ``IMUPlacer.h``) rotates the data "so Y-axis is up" before use, and the
  OpenSense examples shipped with opensim-core (``OpenSense_CalibrateModel.m``) set it to
  ``(-pi/2, 0, 0)`` for Xsens data. Xsens' own orientation output (``q_GS``, sensor to global,
  ``q0`` scalar first, global frame ENU by default, as read by OpenSim's
  ``XsensDataReader``) is z-up ENU too, so a magcal file is a drop-in replacement for the
  ``*_orientations.sto`` that OpenSense makes from an MT Manager take: use the same
  ``sensor_to_opensim_rotations = -1.5707963 0 0`` in the IMU placer and the IMU inverse
  kinematics tool. Heading (which way the model faces) is then set by the placer's
  ``base_imu_label`` / ``base_heading_axis`` heading correction, as for Xsens data.

Several recordings of one take go into one file on a common time base (see
:func:`common_time_base`): the first recording's sample times within the span every recording
covers; the other units' orientations are interpolated there (spherical linear interpolation)
unless their sample times are the same, when they are copied exactly.
"""

from __future__ import annotations

import io
import re
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Slerp

from ..errors import InputError
from ..geometry import rotation_from_wxyz, wxyz
from ..outputs import write_atomic
from ..segments import opensense_column

OPENSIM_VERSION = "4.5"
#: Same sample times when every time stamp agrees to this (seconds).
SAME_TIME_S = 1e-9
#: The stated rate is written as DataRate when it agrees with the samples to this fraction.
RATE_AGREEMENT = 0.01
COLUMN_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")


def sensor_columns(recordings) -> tuple[list[str], list[str]]:
    """The column per recording, and notes: ``<label>_imu`` from its ``# segment:`` line by
    :func:`magcal.segments.opensense_column` (any words: ``left thigh`` -> ``femur_l_imu``),
    else from its unit id or file stem, with a note. Two columns with one name are refused."""
    names, notes = [], []
    for recording in recordings:
        segment = recording.meta.get("segment")
        if segment:
            names.append(opensense_column(segment))
            continue
        names.append(opensense_column(recording.meta.get("unit_id")
                                      or recording.name.split(".")[0]))
        notes.append(f"{recording.name} has no '# segment:' line: its column is "
                     f"{names[-1]}; rename it after the model body (or import with "
                     "--segment) for the IMU placer to find it")
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise InputError(f"two recordings would both be column {', '.join(repeated)}: each "
                         "unit needs its own segment (# segment: line, or import --segment)")
    return names, notes


def write_take(path: str | Path, recordings, estimates) -> tuple[np.ndarray, list[str],
                                                                 list[str]]:
    """One OpenSense file of several recordings' orientations (each a PostureEstimate): a
    column each (:func:`sensor_columns`) on the common time base, ``DataRate`` the first
    recording's stated rate where its samples agree, else the measured one. Returns the time
    base, the column names and the notes about them."""
    names, notes = sensor_columns(recordings)
    time, quats = common_time_base([(e.time, e.quat) for e in estimates], names)
    write_sto(path, time, dict(zip(names, quats, strict=True)), data_rate(recordings[0], time))
    return time, names, notes


def data_rate(recording, time: np.ndarray) -> float:
    """The recording's ``# rate_hz:`` where it agrees with ``time`` to 1 %, else measured."""
    measured = 1.0 / float(np.median(np.diff(time))) if len(time) > 1 else 0.0
    try:
        nominal = float(recording.meta.get("rate_hz", "nan"))
    except ValueError:
        nominal = float("nan")
    return nominal if abs(nominal - measured) <= RATE_AGREEMENT * measured else measured


def sto_text(time: np.ndarray, columns: dict[str, np.ndarray], rate_hz: float) -> str:
    """The ``.sto`` text for ``columns`` (name -> (N, 4) ``w, x, y, z``) at ``time``."""
    for name, quat in columns.items():
        if not COLUMN_NAME.match(name):
            raise InputError(f"OpenSense column name '{name}' may hold only letters, digits, "
                             "'_', '.' and '-': rename the segment")
        if quat.shape != (len(time), 4):
            raise ValueError(f"{name}: {quat.shape} quaternions for {len(time)} times")
    buffer = io.StringIO()
    buffer.write(f"DataRate={rate_hz:.6f}\nDataType=Quaternion\nversion=3\n"
                 f"OpenSimVersion={OPENSIM_VERSION}\nendheader\n")
    buffer.write("\t".join(["time", *columns]) + "\n")
    cells = [np.char.mod("%.9f", time)]
    for quat in columns.values():
        text = np.char.mod("%.9f", quat)
        cells.append([",".join(row) for row in text])
    for row in zip(*cells, strict=True):
        buffer.write("\t".join(row) + "\n")
    return buffer.getvalue()


def write_sto(path: str | Path, time: np.ndarray, columns: dict[str, np.ndarray],
              rate_hz: float) -> Path:
    write_atomic(Path(path), sto_text(np.asarray(time, float), columns, rate_hz))
    return Path(path)


def read_sto(path: str | Path) -> tuple[dict[str, str], np.ndarray, dict[str, np.ndarray]]:
    """(header key=values, time, column name -> (N, 4) ``w, x, y, z``) of a quaternion .sto."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read {path}: {exc}") from None
    if "endheader" not in (line.strip() for line in lines):
        raise InputError(f"{path} is not an OpenSim .sto file: no 'endheader' line")
    end = [line.strip() for line in lines].index("endheader")
    header = dict(line.split("=", 1) for line in lines[:end] if "=" in line)
    names = lines[end + 1].split("\t")
    if names[0] != "time":
        raise InputError(f"{path}: the first column must be 'time', not '{names[0]}'")
    rows = [line.split("\t") for line in lines[end + 2:] if line.strip()]
    time = np.array([float(row[0]) for row in rows])
    columns = {name: np.array([[float(v) for v in row[i].split(",")] for row in rows])
               for i, name in enumerate(names[1:], start=1)}
    return header, time, columns


def common_time_base(series: list[tuple[np.ndarray, np.ndarray]],
                     names: list[str]) -> tuple[np.ndarray, list[np.ndarray]]:
    """Put several (time, quaternions) series on the first one's times within the overlap.

    Times must share one origin (one clock, as a synchronised take or a multi-unit recording
    gives). A series whose times equal the grid's is copied exactly; the others are
    interpolated by slerp. Refused when the spans do not overlap.
    """
    start = max(t[0] for t, _ in series)
    stop = min(t[-1] for t, _ in series)
    if stop <= start:
        spans = ", ".join(f"{n} {t[0]:.3f}-{t[-1]:.3f} s"
                          for n, (t, _) in zip(names, series, strict=True))
        raise InputError(f"the recordings do not overlap in time ({spans}): they must come "
                         "from one take, with time_s on one clock")
    grid_time = series[0][0]
    inside = (grid_time >= start - SAME_TIME_S) & (grid_time <= stop + SAME_TIME_S)
    grid = grid_time[inside]
    out = []
    for time, quat in series:
        same = np.flatnonzero((time >= start - SAME_TIME_S) & (time <= stop + SAME_TIME_S))
        if len(same) == len(grid) and np.all(np.abs(time[same] - grid) <= SAME_TIME_S):
            out.append(quat[same])
            continue
        slerp = Slerp(time, rotation_from_wxyz(quat))
        out.append(wxyz(slerp(np.clip(grid, time[0], time[-1]))))
    return grid, out

