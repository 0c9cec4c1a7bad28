"""Posture (orientation) estimation: gyro integration and VQF sensor fusion.

Every estimator returns a :class:`PostureEstimate`: body -> world quaternions (Hamilton,
``w, x, y, z``, CONTRACTS.md section 1), the roll/pitch/yaw derived from them, and the
settings that produced them, so that every table and file can say how it was made.

- :func:`integrate_gyro`: the paper's "gyro sensor" row, exact quaternion integration of the
  gyroscope alone (no bias removal, no gravity, no magnetometer) from a start orientation.
- :func:`fuse_vqf`: VQF (Laidig & Seel 2023), offline (acausal) or real-time, 6D (gyro +
  accelerometer) or 9D (+ magnetometer, raw or calibrated). VQF's world frame is ENU with
  heading from the magnetometer (x east, y north, z up), the contract's fusion frame; its
  quaternions are ``w, x, y, z`` body -> world, as ours (checked in tests/test_posture.py).

Magnetic disturbance rejection and the profile's quality (:func:`rejection_settings`).
VQF flags the field as disturbed when its norm leaves the reference norm by more than
``magNormTh`` (10 %) or its dip (from VQF's real-time 6D orientation) leaves the reference dip
by more than ``magDipTh`` (10 deg); while flagged the heading is the gyro's alone for up to
``magMaxRejectionTime`` (60 s). The first reference is accepted only after ``magNewFirstTime``
(5 s) of motion within both thresholds. These defaults are made for any magnetometer, and
they cost accuracy where the field is undisturbed: in fast motion (running with a phone) the
real-time inclination error moves the dip by more than 10 deg, the field is never accepted or
keeps being rejected, and the heading drifts on the gyro for a minute at a time (measured on
the real phone trials: 13.6 deg heading RMSE with rejection on, 4.3 deg off).

A calibrated field has norm 1 by construction, and the profile states how closely: its
field-norm spread and residual ``r`` (``max`` of both) on the calibration recording. When
``NORM_TEST_MARGIN * r <= magNormTh`` the norm test alone separates a disturbance from the
calibration's own error with that margin (3 sigma), so the dip test need not carry detection
and is widened to ``GOOD_PROFILE_DIP_TH_DEG`` (it then only catches disturbances that turn
the field without changing its norm by 10 %, and no longer the fusion's own inclination
error), and the first reference is accepted after ``GOOD_PROFILE_NEW_FIRST_TIME_S`` of motion,
because a calibrated field's norm does not depend on the orientation the unit happens to show.
The norm threshold stays at VQF's 10 %: rooms are not homogeneous to better than that (the
real phone trials' calibrated norm varies by +-10 % without a disturbance), so tightening it
rejects the room. Without a profile, with a profile that states no field-norm numbers, with
``r`` above a third of the threshold or with a ``fail`` verdict, VQF's defaults are kept.

A lower-rate magnetometer (rows without a field sample, CONTRACTS.md 2): VQF takes one
magnetometer sample per gyro sample. Its real-time filter skips a ``[0, 0, 0]`` sample, but
its offline filter does not (it turns every sample into a heading disagreement, ``atan2(0,
0) = 0`` for a zero one, and filters those), and a NaN would poison either. So every row
without a field gets the last field sample turned into that row's body frame by the gyro
(:func:`hold_field`): no heading information is invented, VQF runs at the inertial rate on
every row, and its magnetometer gain (set by a time constant) weighs the field per second as
at full rate.
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import vqf
from scipy.spatial.transform import Rotation

from .calibration.model import Calibration
from .errors import InputError
from .geometry import euler_deg, rotation_from_euler_deg, rotation_from_wxyz, wxyz
from .recording import TIME, Recording, write_atomic

POSTURE_COLUMNS = (TIME, "qw", "qx", "qy", "qz", "roll_deg", "pitch_deg", "yaw_deg")
VQF_VARIANTS = ("offline", "real-time")
#: Accelerometer samples averaged to level the gyro-only start when there is no reference.
LEVELLING_SAMPLES = 10
#: VQF's own norm threshold for a disturbed field (relative to the reference norm).
VQF_NORM_TH = 0.1
#: A profile is good when its field-norm residual is at most VQF_NORM_TH / NORM_TEST_MARGIN.
NORM_TEST_MARGIN = 3.0
GOOD_PROFILE_DIP_TH_DEG = 20.0
GOOD_PROFILE_NEW_FIRST_TIME_S = 2.0


@dataclass
class PostureEstimate:
    """Orientation per recording sample and how it was estimated."""

    time: np.ndarray
    quat: np.ndarray  # (N, 4) w, x, y, z, body -> world
    settings: dict
    diagnostics: dict = field(default_factory=dict)  # per-sample flags the estimator reports

    @property
    def rotation(self) -> Rotation:
        return rotation_from_wxyz(self.quat)

    @property
    def euler_deg(self) -> np.ndarray:
        return euler_deg(self.rotation)

    def describe(self) -> str:
        """The settings in one line, e.g. ``vqf offline 9D, magnetometer calibrated (...)``."""
        s = self.settings
        if s["estimator"] == "gyro-integration":
            return f"gyro integration only, start {s['start']}"
        rejection = "on" if s["params"].get("magDistRejectionEnabled", True) else "off"
        tuned = f" ({s['rejection_settings']})" if s.get("rejection_settings") else ""
        return (f"VQF {s['variant']} {s['dimensions']}, magnetometer {s['magnetometer']}, "
                f"magnetic disturbance rejection {rejection}{tuned}")

    def to_csv_text(self) -> str:
        table = np.column_stack([self.time, self.quat, self.euler_deg])
        buffer = io.StringIO()
        buffer.write(",".join(POSTURE_COLUMNS) + "\n")
        np.savetxt(buffer, table, delimiter=",", fmt="%.10g")
        return buffer.getvalue()

    def save(self, path: str | Path) -> Path:
        """Write ``time_s, qw, qx, qy, qz, roll_deg, pitch_deg, yaw_deg`` atomically."""
        write_atomic(Path(path), self.to_csv_text())
        return Path(path)


def reference_quaternions(recording: Recording) -> np.ndarray | None:
    """The reference orientation as ``w, x, y, z`` rows (NaN where missing), or None.

    Quaternion columns win over Euler columns when a recording has both.
    """
    if recording.ref_quat is not None:
        q = np.array(recording.ref_quat, dtype=float)
    elif recording.ref_euler_deg is not None:
        euler = np.asarray(recording.ref_euler_deg, dtype=float)
        q = np.full((len(euler), 4), np.nan)
        valid = np.isfinite(euler).all(axis=1)
        q[valid] = wxyz(rotation_from_euler_deg(euler[valid]))
    else:
        return None
    valid = np.isfinite(q).all(axis=1) & (np.linalg.norm(np.nan_to_num(q), axis=1) > 0.5)
    q[~valid] = np.nan
    q[valid] /= np.linalg.norm(q[valid], axis=1, keepdims=True)
    return q


def levelled_start(acc: np.ndarray) -> Rotation:
    """Roll and pitch from the mean specific force of the first samples, yaw 0."""
    ax, ay, az = np.mean(acc[:LEVELLING_SAMPLES], axis=0)
    roll = np.degrees(np.arctan2(ay, az))
    pitch = np.degrees(np.arctan2(-ax, np.hypot(ay, az)))
    return rotation_from_euler_deg(np.array([roll, pitch, 0.0]))


def cumulative_product(steps: Rotation) -> Rotation:
    """``P[i] = steps[0] * ... * steps[i]`` by a log2(N)-step vectorised prefix scan."""
    product = steps
    shift = 1
    while shift < len(product):
        product = Rotation.concatenate([product[:shift], product[:-shift] * product[shift:]])
        shift *= 2
    return product


def integrate_gyro(recording: Recording, start: Rotation | np.ndarray | None = None,
                   start_index: int | None = None) -> PostureEstimate:
    """Exact integration of the body-frame rate: ``q[k+1] = q[k] * exp(w dt)``.

    Over each interval the rate is taken as the mean of its two samples. ``start`` is the
    orientation at sample ``start_index`` (a Rotation or ``w, x, y, z``); by default the
    reference's first valid sample, else a start levelled from the accelerometer (yaw 0).
    """
    recording.require_samples(2, "posture estimation")
    if start is None:
        start, start_index, label = _default_start(recording)
    else:
        label = "given"
        start = start if isinstance(start, Rotation) else rotation_from_wxyz(start)
    start_index = start_index or 0
    rate = (recording.gyr[1:] + recording.gyr[:-1]) / 2
    steps = Rotation.from_rotvec(rate * np.diff(recording.time)[:, None])
    relative = Rotation.concatenate([Rotation.identity(), cumulative_product(steps)])
    orientation = start * relative[start_index].inv() * relative
    return PostureEstimate(recording.time, wxyz(orientation),
                           {"estimator": "gyro-integration", "start": label,
                            "start_index": int(start_index)})


def _default_start(recording: Recording) -> tuple[Rotation, int, str]:
    reference = reference_quaternions(recording)
    if reference is not None and np.isfinite(reference[:, 0]).any():
        index = int(np.argmax(np.isfinite(reference[:, 0])))
        return rotation_from_wxyz(reference[index]), index, f"reference sample {index}"
    return levelled_start(recording.acc), 0, "levelled from the accelerometer, yaw 0"


def rejection_settings(calibration: Calibration | None) -> tuple[dict, str]:
    """The disturbance-rejection VQFParams a calibration's quality allows, and why.

    Empty (VQF's defaults) unless the profile is good: see the module docstring."""
    quality = calibration.quality if calibration is not None else {}
    spread, residual = quality.get("field_norm_spread"), quality.get("residual_rms")
    if spread is None or residual is None or quality.get("verdict") == "fail":
        return {}, ""
    norm_error = max(float(spread), float(residual))
    if not NORM_TEST_MARGIN * norm_error <= VQF_NORM_TH:  # NaN counts as poor
        return {}, ""
    settings = {"magDipTh": GOOD_PROFILE_DIP_TH_DEG,
                "magNewFirstTime": GOOD_PROFILE_NEW_FIRST_TIME_S}
    reason = (f"good profile, field-norm residual {100 * norm_error:.1f} %: dip threshold "
              f"{GOOD_PROFILE_DIP_TH_DEG:g} deg, first field after "
              f"{GOOD_PROFILE_NEW_FIRST_TIME_S:g} s")
    return settings, reason


def fuse_vqf(recording: Recording, calibration: Calibration | None = None, *,
             use_mag: bool = True, mag_rejection: bool = True, variant: str = "offline",
             params: dict | None = None, profile_settings: bool = True) -> PostureEstimate:
    """VQF orientation: 9D with the magnetometer (calibrated when ``calibration`` is given,
    else raw readings), 6D with ``use_mag=False``.

    ``mag_rejection`` switches VQF's magnetic disturbance rejection; with it on and
    ``profile_settings``, a good profile's quality relaxes the rejection settings
    (:func:`rejection_settings`). ``params`` overrides any VQFParams, those included. VQF
    assumes a fixed rate: the median sampling interval is used.
    """
    if variant not in VQF_VARIANTS:
        raise InputError(f"unknown VQF variant '{variant}': use one of {', '.join(VQF_VARIANTS)}")
    if calibration is not None and not use_mag:
        raise InputError("a calibration was given but the magnetometer is disabled: "
                         "drop the profile or enable the magnetometer")
    recording.require_samples(2, "posture estimation")
    tuned, reason = (rejection_settings(calibration) if mag_rejection and profile_settings
                     else ({}, ""))
    params = {**tuned, **(params or {}), "magDistRejectionEnabled": bool(mag_rejection)}
    ts = recording.sample_period
    gyr, acc = (np.ascontiguousarray(a, dtype=float) for a in (recording.gyr, recording.acc))
    mag, source = _magnetometer_input(recording, calibration, use_mag)
    if variant == "offline":
        out = vqf.offlineVQF(gyr, acc, mag, ts, params)
    else:
        out = vqf.VQF(ts, **params).updateBatch(gyr, acc, mag)
    dimensions = "9D" if mag is not None else "6D"
    quat = np.asarray(out[f"quat{dimensions}"], dtype=float)
    settings = {"estimator": "vqf", "variant": variant, "dimensions": dimensions,
                "magnetometer": source, "sample_period_s": ts, "params": params,
                "rejection_settings": reason}
    diagnostics = {key: np.asarray(out[key]) for key in ("restDetected", "magDistDetected")
                   if key in out}
    return PostureEstimate(recording.time, wxyz(rotation_from_wxyz(quat)), settings, diagnostics)


def _magnetometer_input(recording: Recording, calibration: Calibration | None,
                        use_mag: bool) -> tuple[np.ndarray | None, str]:
    if not use_mag:
        return None, "none"
    if calibration is None:
        field, source = recording.mag, "raw (no calibration)"
    else:
        field, source = calibration.apply(recording.mag), f"calibrated ({calibration.method})"
    if not recording.has_field.all():
        field = hold_field(recording, field, turn=calibration is not None)
        source += (f", field at {recording.mag_rate_hz:.4g} Hz held between samples"
                   + " (turned by the gyro)" * (calibration is not None))
    return np.ascontiguousarray(field, dtype=float), source


def hold_field(recording: Recording, field: np.ndarray, turn: bool = True) -> np.ndarray:
    """``field`` on every row: a row without a sample gets the last sample before it (the
    first sample for the rows before that). ``turn``: ``field`` is the calibrated body-frame
    field, turned by the gyro's rotation since that sample, ``m_k = R_k^T R_j m_j`` with ``R``
    the integrated gyro; otherwise (raw readings, whose offset does not turn) held as is."""
    has = recording.has_field
    last = np.maximum.accumulate(np.where(has, np.arange(len(has)), -1))
    last[last < 0] = np.argmax(has)
    missing = ~has
    held = np.array(field, dtype=float)
    source = last[missing]
    held[missing] = held[source]
    if turn:
        rate = (recording.gyr[1:] + recording.gyr[:-1]) / 2
        steps = Rotation.from_rotvec(rate * np.diff(recording.time)[:, None])
        relative = Rotation.concatenate([Rotation.identity(), cumulative_product(steps)])
        held[missing] = relative[missing].inv().apply(relative[source].apply(held[source]))
    return held
