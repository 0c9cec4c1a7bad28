"""Gyro consistency: does the calibrated field turn as the gyro says? For any calibration.

A body-frame field of constant world direction must, over short windows, equal at the
window's end its value at the start carried forward by the gyro. A calibration that is off by
an affine map (a misalignment to the gyro, a wrong soft iron or gain, a wrong offset) breaks
that systematically, and the break identifies the map: the windowed system of
:mod:`.gyro_field` (the one the gyro bias is estimated with), here over windows of
``WINDOW_S`` that do not overlap, solved for the map, the gyro bias and the magnetometer's
lag and iterated on the corrected field. The correction ``(C, D)`` found then says how far
the calibration's field directions are from the gyro's, over the whole sphere of directions:
the median direction error the verdict promises about (CONTRACTS.md 3), with a 1-sigma from
the least-squares covariance (parameter draws). What the motion did not determine shows as a
large sigma: "not known".

Only the field rows are used (a lower-rate magnetometer's NaN rows are bridged by the gyro).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..geometry import angle_between_deg, fibonacci_sphere
from ..recording import Recording
from .gyro_field import N_UNKNOWNS, Windows, fit_gyro_field, window_ends
from .model import Calibration

WINDOW_S = 0.25    # short: a gyro bias of 2 deg/s turns the field by 0.5 deg in one window
WINDOWS = Windows(WINDOW_S)  # consecutive, not overlapping
ITERATIONS = 6
SETTLED = (np.inf, 1e-6, 1e-6, np.inf)  # a round that moves K and c less than this ends them
MIN_WINDOWS = 12
DRAWS = 64         # parameter draws for the 1-sigma of the direction error
_SPHERE = fibonacci_sphere(500)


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
    ends = window_ends(recording, WINDOWS)
    if len(ends[0]) < MIN_WINDOWS:
        return None
    field = calibration.apply(recording.mag)
    fit = fit_gyro_field(recording, field, WINDOWS, ends, ITERATIONS, SETTLED)
    size = float(np.nanmean(np.linalg.norm(field @ fit.correction.T + fit.offset, axis=1)))
    correction, offset = fit.correction / size, fit.offset / size  # the true field has size 1
    error, sigma = _direction_error(correction, offset, fit.covariance)
    turn, turn_sigma = _misalignment(correction, fit.covariance)
    return Consistency(correction, offset, fit.bias_rad_s, fit.lag_s, error, sigma, turn,
                       turn_sigma, float(np.degrees(fit.first_rms)), fit.windows)


def _errors_over_sphere(correction, offset) -> np.ndarray:
    """Direction error (deg) of the calibration for each true direction v: its field is
    ``C^-1 (v - D)``."""
    seen = np.linalg.solve(correction, (_SPHERE - offset).T).T
    return angle_between_deg(seen, _SPHERE)


def _direction_error(correction, offset, covariance) -> tuple[float, float]:
    error = float(np.median(_errors_over_sphere(correction, offset)))
    draws = np.random.default_rng(0).multivariate_normal(
        np.zeros(N_UNKNOWNS), covariance, DRAWS, method="eigh")
    spread = []
    for d in draws:  # the field corrected by a drawn K, c: (I + K)^-1 (m - c)
        undo = np.linalg.inv(np.eye(3) + d[3:12].reshape(3, 3))
        spread.append(np.median(_errors_over_sphere(undo @ correction,
                                                    undo @ (offset - d[12:15]))))
    return error, float(np.sqrt(np.mean((np.asarray(spread) - error) ** 2)))


def _misalignment(correction, covariance) -> tuple[float, float]:
    """Angle (deg) of the rotation in ``C``'s polar decomposition, and its 1-sigma from the
    antisymmetric part of K."""
    u, _, vt = np.linalg.svd(correction)
    rotation = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    angle = np.degrees(np.linalg.norm(Rotation.from_matrix(rotation).as_rotvec()))
    # the rotation vector of K is (K32 - K23, K13 - K31, K21 - K12) / 2; K_ij is unknown 3 + 3i + j
    pick = np.zeros((3, N_UNKNOWNS))
    for row, (a, b) in enumerate(((7, 5), (2, 6), (3, 1))):
        pick[row, 3 + a], pick[row, 3 + b] = 0.5, -0.5
    sigma = np.sqrt(np.max(np.linalg.eigvalsh(pick @ covariance @ pick.T)))
    return float(angle), float(np.degrees(sigma))


