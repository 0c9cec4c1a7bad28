"""Quality numbers users know from today's tools, for any calibration.

- ``field_norm_spread``: MotionCal's "variance", ``std|m| / mean|m|`` of the calibrated field.
- ``residual_rms``: ArduPilot's "fitness", RMS of ``|m| - 1`` (fraction of the field).
- ``gaps``: MotionCal-style coverage: the share of 100 nearly equal-area sphere regions (the
  Voronoi cells of a 100-point golden-spiral lattice) that no calibrated field direction hits.
- ``rotation_deg``: rotation seen about each body axis, ``integral |w_i| dt``.
- ``excitation``: the rotation-axis spread (see :func:`rotation_axis_spread`).
"""

from __future__ import annotations

import numpy as np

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


def motion_span(recording: Recording) -> tuple[int, int]:
    """Sample range of the recording without long rest at its ends (each end keeps
    ``REST_KEPT_S``). The paper's filters model no gyro bias: during a long rest the bias
    turns their predicted field while the readings stay put, which can derail the estimate
    (seen on BROAD's 40-50 s of rest before the motion), and the rest adds no information."""
    n = len(recording)
    window = max(1, int(round(SMOOTHING_S * recording.rate_hz)))
    rate = np.linalg.norm(recording.gyr, axis=1)
    kernel = np.ones(window) / window
    moving = np.flatnonzero(np.convolve(rate, kernel, mode="same") > MOVING_RAD_S)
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
        "rate_hz": recording.rate_hz,
        "rotation_deg": rotation_per_axis_deg(recording).tolist(),
        "rotation_axis_spread": rotation_axis_spread(recording).tolist(),
    }


def field_numbers(recording: Recording, calibration: Calibration) -> dict:
    """How well a calibration explains the readings (those rows with a field sample): norm
    residual, spread, coverage."""
    m = calibration.apply(recording.field_mag)
    norm = np.linalg.norm(m, axis=1)
    return {
        "field_samples": len(m),
        "mag_rate_hz": recording.mag_rate_hz,
        "residual_rms": float(np.sqrt(np.mean((norm - 1.0) ** 2))),
        "field_norm_spread": float(np.std(norm) / np.mean(norm)),
        "gaps_percent": gaps_percent(m),
    }


def quality_numbers(recording: Recording, calibration: Calibration) -> dict:
    return {**motion_numbers(recording), **field_numbers(recording, calibration)}
