"""Gyro consistency: does the calibrated field turn as the gyro says? For any calibration.

A body-frame field of constant world direction obeys ``dm/dt = -(w - b_g) x m``. Over short
windows the field measured at the window's end must equal the field at its start carried
forward by the gyro. A calibration that is off by an affine map (a misalignment to the gyro, a
wrong soft iron or gain, a wrong offset) breaks that systematically, and the break identifies
the map: with ``y = (I + E) m + d`` the true field (up to its size), integrating over a window

    dm + E dm + int w x (m + E m + d) dt = tau int dw/dt x m dt - (int m dt) x b_g

is linear in the small unknowns ``E`` (3x3, trace fixed: the field's size is not observable
this way), ``d``, the gyro bias ``b_g`` and the magnetometer's lag ``tau``; solved by least
squares over non-overlapping windows and iterated on the corrected field. The correction
``(C, D)`` found then says how far the calibration's field directions are from the gyro's,
over the whole sphere of directions: the median direction error the verdict promises about
(CONTRACTS.md 3), with a 1-sigma from the least-squares covariance (parameter draws). What the
motion did not determine shows as a large sigma: "not known".

Only the field rows are used (a lower-rate magnetometer's NaN rows are bridged by the gyro).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..geometry import angle_between_deg, fibonacci_sphere
from ..recording import Recording
from .model import Calibration

WINDOW_S = 0.25    # short: a gyro bias of 2 deg/s turns the field by 0.5 deg in one window
ITERATIONS = 6
MIN_WINDOWS = 12
DRAWS = 64         # parameter draws for the 1-sigma of the direction error
_SPHERE = fibonacci_sphere(500)
_PARAMETERS = 16   # E (9), d (3), b_g (3), tau (1)


@dataclass(frozen=True)
class Consistency:
    """What the gyro says about a calibration's field (see the module's docstring)."""

    correction: np.ndarray      # C: the true unit field is C m + D
    offset: np.ndarray          # D
    gyro_bias_rad_s: np.ndarray
    lag_s: float
    error_deg: float            # median over the sphere of the calibration's direction error
    error_sigma_deg: float
    misalignment_deg: float     # the rotation part of C
    misalignment_sigma_deg: float
    inconsistency_deg: float    # RMS window residual before the correction, as an angle
    windows: int

    def to_dict(self) -> dict:
        """The profile's ``quality.gyro_consistency`` (what the verdict grades)."""
        return {"error_deg": self.error_deg, "error_sigma_deg": self.error_sigma_deg,
                "misalignment_deg": self.misalignment_deg,
                "misalignment_sigma_deg": self.misalignment_sigma_deg,
                "gyro_bias_rad_s": self.gyro_bias_rad_s.tolist(), "lag_s": self.lag_s,
                "inconsistency_deg": self.inconsistency_deg, "windows": self.windows}


def gyro_consistency(recording: Recording, calibration: Calibration) -> Consistency | None:
    """The gyro's view of ``calibration`` on ``recording``; None when the recording has too
    few windows to say anything."""
    has_field = np.isfinite(recording.mag).all(axis=1)
    field = calibration.apply(recording.mag[has_field])
    time = recording.time[has_field]
    turned = _gyro_turn(recording)[has_field]   # integral of w dt up to each field row
    rate = recording.gyr[has_field]
    per_window = max(1, int(round(WINDOW_S / np.median(np.diff(time)))))
    windows = (len(time) - 1) // per_window
    if windows < MIN_WINDOWS:
        return None
    correction, offset, bias = np.eye(3), np.zeros(3), np.zeros(3)
    first = None
    for _ in range(ITERATIONS):
        m = field @ correction.T + offset
        rows, residual = _window_equations(m, time, turned - np.outer(time - time[0], bias),
                                           rate - bias, per_window)
        step, covariance, rms = _solve(rows, residual)
        first = rms if first is None else first
        e = step[:9].reshape(3, 3)
        correction = (np.eye(3) + e) @ correction
        offset = (np.eye(3) + e) @ offset + step[9:12]
        bias = bias + step[12:15]
        lag = step[15]
        if np.max(np.abs(step[:12])) < 1e-6:
            break
    scale = float(np.mean(np.linalg.norm(field @ correction.T + offset, axis=1)))
    correction, offset = correction / scale, offset / scale  # the true field has size 1
    error, sigma = _direction_error(correction, offset, covariance)
    turn, turn_sigma = _misalignment(correction, covariance)
    return Consistency(correction, offset, bias, float(lag), error, sigma, turn,
                       turn_sigma, float(np.degrees(first)), windows)


def _gyro_turn(recording: Recording) -> np.ndarray:
    """Cumulative ``integral w dt`` (trapezoid) at every row."""
    dt = np.diff(recording.time)[:, None]
    steps = 0.5 * (recording.gyr[1:] + recording.gyr[:-1]) * dt
    return np.vstack([np.zeros(3), np.cumsum(steps, axis=0)])


def _window_equations(m, time, turned, rate, per_window):
    """Rows (3 per window, 16 columns) and the residual ``dm + int w x m dt`` per window."""
    dm = np.diff(m, axis=0)
    mid = 0.5 * (m[1:] + m[:-1])
    w = np.diff(turned, axis=0)                     # rotation vector of each interval
    dw = np.diff(rate, axis=0)                      # change of rate (for the lag)
    dt = np.diff(time)[:, None]
    residual = dm + np.cross(w, mid)
    n = len(dm)
    columns = np.empty((n, 3, _PARAMETERS))
    unit = np.eye(3)
    for i in range(3):
        w_cross_e = np.cross(w, unit[i])            # w x e_i
        for j in range(3):
            columns[:, :, 3 * i + j] = -(dm[:, j:j + 1] * unit[i] + mid[:, j:j + 1] * w_cross_e)
        columns[:, :, 9 + i] = -w_cross_e           # offset d
        columns[:, :, 12 + i] = -np.cross(mid * dt, unit[i])  # -(int m dt) x b_g
    columns[:, :, 15] = np.cross(dw, mid)           # lag tau
    used = (n // per_window) * per_window
    sums = lambda a: a[:used].reshape(-1, per_window, *a.shape[1:]).sum(axis=1)  # noqa: E731
    return sums(columns).reshape(-1, _PARAMETERS), sums(residual).reshape(-1)


def _solve(rows, residual):
    """Robust (Huber-weighted) least squares with ``trace E = 0``; the step, its covariance
    and the RMS residual per window (rad, as the field is a unit vector)."""
    trace = np.zeros(_PARAMETERS)
    trace[[0, 4, 8]] = 1.0
    weights = np.ones(len(residual))
    for _ in range(3):
        a = np.vstack([rows * weights[:, None], 1e3 * trace])
        step, *_ = np.linalg.lstsq(a, np.append(residual * weights, 0.0), rcond=None)
        error = np.linalg.norm((residual - rows @ step).reshape(-1, 3), axis=1)
        limit = 2.5 * np.median(error) + 1e-12
        weights = np.repeat(np.minimum(1.0, limit / np.maximum(error, 1e-12)), 3)
    dof = max(len(residual) - _PARAMETERS + 1, 1)
    variance = np.sum((weights * (residual - rows @ step)) ** 2) / dof
    normal = np.vstack([rows * weights[:, None], 1e3 * trace])
    covariance = variance * np.linalg.pinv(normal.T @ normal)
    rms = float(np.sqrt(np.mean(np.sum(residual.reshape(-1, 3) ** 2, axis=1))))
    return step, covariance, rms


def _errors_over_sphere(correction, offset) -> np.ndarray:
    """Direction error (deg) of the calibration for each true direction v: its field is
    ``C^-1 (v - D)``."""
    seen = np.linalg.solve(correction, (_SPHERE - offset).T).T
    return angle_between_deg(seen, _SPHERE)


def _direction_error(correction, offset, covariance) -> tuple[float, float]:
    error = float(np.median(_errors_over_sphere(correction, offset)))
    draws = np.random.default_rng(0).multivariate_normal(
        np.zeros(_PARAMETERS), covariance, DRAWS, method="eigh")
    spread = []
    for d in draws:
        e = np.eye(3) + d[:9].reshape(3, 3)
        spread.append(np.median(_errors_over_sphere(e @ correction, e @ offset + d[9:12])))
    return error, float(np.sqrt(np.mean((np.asarray(spread) - error) ** 2)))


def _misalignment(correction, covariance) -> tuple[float, float]:
    """Angle (deg) of the rotation in ``C``'s polar decomposition, and its 1-sigma from the
    antisymmetric part of E."""
    u, _, vt = np.linalg.svd(correction)
    rotation = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    angle = np.degrees(np.linalg.norm(Rotation.from_matrix(rotation).as_rotvec()))
    # the rotation vector of E is (E32 - E23, E13 - E31, E21 - E12) / 2
    pick = np.zeros((3, _PARAMETERS))
    for row, (a, b) in enumerate(((7, 5), (2, 6), (3, 1))):
        pick[row, a], pick[row, b] = 0.5, -0.5
    sigma = np.sqrt(np.max(np.linalg.eigvalsh(pick @ covariance @ pick.T)))
    return float(angle), float(np.degrees(sigma))


