"""Quality numbers users know from today's tools, for any calibration.

- ``field_norm_spread``: MotionCal's "variance", ``std|m| / mean|m|`` of the calibrated field.
- ``residual_rms``: ArduPilot's "fitness", RMS of ``|m| - 1`` (fraction of the field).
- ``gaps_percent``: MotionCal-style coverage, a property of the recording (one number for
  every method): the share of 100 nearly equal-area sphere regions (the Voronoi cells of a
  100-point golden-spiral lattice) that no field direction hits while the segment moves. The
  directions are the field's first direction carried through the motion by the gyro
  (:func:`coverage_numbers`): a method's own wrong soft iron spread its field over more of
  the sphere than the recording visited, and a still unit's noise ball covered it all.
- ``rotation_deg``: rotation seen about each body axis, ``integral |w_i| dt``.
- ``moving_s``: time in motion (gyro rate above ``MOVING_RAD_S``, smoothed over
  ``SMOOTHING_S``).
- ``rotation_axis_spread``: see :func:`rotation_axis_spread`.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from ..geometry import fibonacci_sphere
from ..recording import Recording
from .model import Calibration

N_REGIONS = 100
_REGIONS = fibonacci_sphere(N_REGIONS)


def coverage_counts(directions: np.ndarray) -> np.ndarray:
    """Samples per sphere region for unit (or any non-zero) direction rows."""
    unit = directions / np.linalg.norm(directions, axis=1, keepdims=True)
    nearest = np.argmax(unit @ _REGIONS.T, axis=1)
    return np.bincount(nearest, minlength=N_REGIONS)


def gaps_percent(directions: np.ndarray) -> float:
    return float(100.0 * np.mean(coverage_counts(directions) == 0))


def rotation_per_axis_deg(recording: Recording) -> np.ndarray:
    dt = np.diff(recording.time)[:, None]
    return np.degrees(np.sum(np.abs(recording.gyr[1:]) * dt, axis=0))


def rotation_axis_spread(recording: Recording) -> np.ndarray:
    """Eigenvalues (descending, rad^2) of ``sum(w w^T dt) / T``: how much rotation was seen
    about each principal direction. One large and two tiny values is single-axis motion."""
    dt = np.diff(recording.time)
    w = recording.gyr[1:]
    moment = (w * dt[:, None]).T @ w / max(recording.duration, 1e-9)
    return np.sort(np.linalg.eigvalsh(moment))[::-1]


#: Rest at either end longer than this is left out of the paper's filters (see motion_span).
MAX_REST_S = 3.0
REST_KEPT_S = 1.0
#: Moving: the gyro rate averaged over SMOOTHING_S exceeds MOVING_RAD_S (also what the
#: validation scores, :mod:`magcal.validation`).
MOVING_RAD_S = 0.2
SMOOTHING_S = 0.5


def moving_mask(recording: Recording) -> np.ndarray:
    """Rows where the segment moves: gyro rate averaged over ``SMOOTHING_S`` above
    ``MOVING_RAD_S``."""
    window = max(1, int(round(SMOOTHING_S * recording.rate_hz)))
    rate = np.linalg.norm(recording.gyr, axis=1)
    return np.convolve(rate, np.ones(window) / window, mode="same") > MOVING_RAD_S


def motion_span(recording: Recording) -> tuple[int, int]:
    """Sample range of the recording without long rest at its ends (each end keeps
    ``REST_KEPT_S``). The paper's filters model no gyro bias: during a long rest the bias
    turns their predicted field while the readings stay put, which can derail the estimate
    (seen on BROAD's 40-50 s of rest before the motion), and the rest adds no information."""
    n = len(recording)
    moving = np.flatnonzero(moving_mask(recording))
    if not len(moving):
        return 0, n
    keep = int(round(REST_KEPT_S * recording.rate_hz))
    longest = int(round(MAX_REST_S * recording.rate_hz))
    start = moving[0] - keep if moving[0] > longest else 0
    stop = moving[-1] + 1 + keep if n - 1 - moving[-1] > longest else n
    return int(max(start, 0)), int(min(stop, n))


def motion_numbers(recording: Recording) -> dict:
    """What the motion gave, whatever the method: length and rotation."""
    return {
        "samples": len(recording),
        "duration_s": recording.duration,
        "rate_hz": float(f"{recording.rate_hz:.6g}"),  # 100.0, not 100.00000000000213
        "moving_s": float(np.sum(moving_mask(recording)) * recording.sample_period),
        "rotation_deg": rotation_per_axis_deg(recording).tolist(),
        "rotation_axis_spread": rotation_axis_spread(recording).tolist(),
    }


def field_numbers(recording: Recording, calibration: Calibration) -> dict:
    """How well a calibration explains the readings (those rows with a field sample): norm
    residual and spread."""
    m = calibration.apply(recording.field_mag)
    norm = np.linalg.norm(m, axis=1)
    return {
        "field_samples": len(m),
        "mag_rate_hz": recording.mag_rate_hz,
        "residual_rms": float(np.sqrt(np.mean((norm - 1.0) ** 2))),
        "field_norm_spread": float(np.std(norm) / np.mean(norm)),
    }


def coverage_numbers(recording: Recording, field: np.ndarray, gyro_bias: np.ndarray) -> dict:
    """``gaps_percent`` of the recording: the field direction of its first field row (from
    ``field``, rows, NaN where no field sample) carried through the motion by the gyro
    (``gyro_bias`` removed), counted while the segment moves. The gyro alone spreads it:
    neither a wrong soft iron nor a still unit's noise can."""
    seen = moving_mask(recording)
    first = np.flatnonzero(np.isfinite(field).all(axis=1))
    if not seen.any() or not len(first):
        return {"gaps_percent": 100.0}
    directions = carried_field(recording, field[first[0]], gyro_bias)
    return {"gaps_percent": gaps_percent(directions[seen])}


def carried_field(recording: Recording, start: np.ndarray, gyro_bias: np.ndarray) -> np.ndarray:
    """The body-frame field at every row, ``start`` at the first, turned by the gyro
    (``dm/dt = -(w - b) x m``, each interval's mean rate): an inclusive prefix product of
    the intervals' rotations, in log2(n) batched steps."""
    rates = 0.5 * (recording.gyr[1:] + recording.gyr[:-1]) - gyro_bias
    steps = Rotation.from_rotvec(-rates * np.diff(recording.time)[:, None]).as_matrix()
    shift = 1
    while shift < len(steps):
        steps[shift:] = steps[shift:] @ steps[:-shift]
        shift *= 2
    return np.vstack([start, steps @ start])
