"""Algebraic least-squares ellipsoid fit (Li & Griffiths 2004).

What today's tools do (MotionCal, MATLAB magcal, Magneto): find ``b`` and a symmetric
``S`` such that ``|S^-1 (M - b)| = 1``. It only sees the norm, so any rotation of the
calibrated frame fits equally well: the alignment ``A`` stays the identity. Used as a
baseline and to initialise the paper's filters.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import eig, sqrtm

from ..errors import CalibrationRefused
from .model import Calibration

_K = 4.0  # Li & Griffiths' constraint 4J - I^2 = 1: guarantees an ellipsoid


def _constraint_matrix() -> np.ndarray:
    c = np.zeros((6, 6))
    c[:3, :3] = _K / 2 - 1
    np.fill_diagonal(c[:3, :3], -1.0)
    c[3:, 3:] = -_K * np.eye(3)
    return c


def fit_ellipsoid(mag: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centre ``b`` and symmetric positive-definite ``S`` with ``|S^-1 (M - b)| ~ 1``, fitted
    to the rows with a field sample (a lower-rate magnetometer leaves the others NaN)."""
    mag = np.asarray(mag, dtype=float)
    mag = mag[np.isfinite(mag).all(axis=1)]
    centre0, scale0 = mag.mean(axis=0), mag.std()  # conditioning: work on ~unit data
    x, y, z = ((mag - centre0) / scale0).T
    design = np.array([x * x, y * y, z * z, 2 * y * z, 2 * x * z, 2 * x * y,
                       2 * x, 2 * y, 2 * z, np.ones_like(x)])
    scatter = design @ design.T
    s11, s12, s22 = scatter[:6, :6], scatter[:6, 6:], scatter[6:, 6:]
    s22_inv_s21 = np.linalg.lstsq(s22, s12.T, rcond=None)[0]
    constraint = _constraint_matrix()
    values, vectors = eig(np.linalg.solve(constraint, s11 - s12 @ s22_inv_s21))
    vectors = vectors.real
    # The ellipsoid is the eigenvector satisfying the constraint v^T C v > 0 (Li & Griffiths
    # show there is one; its eigenvalue is the residual, zero for noise-free data).
    admissible = np.einsum("ij,ik,kj->j", vectors, constraint, vectors) > 0
    if not admissible.any():
        raise CalibrationRefused(
            "the magnetometer readings do not span an ellipsoid (too little rotation): "
            "rotate the segment through more orientations", cause="degenerate-ellipsoid")
    candidates = np.flatnonzero(admissible)
    v1 = vectors[:, candidates[np.argmin(np.abs(values.real[candidates]))]]
    v2 = -s22_inv_s21 @ v1
    a, b, c, f, g, h = v1
    quadric = np.array([[a, h, g], [h, b, f], [g, f, c]])
    linear, constant = v2[:3], v2[3]
    centre = -np.linalg.solve(quadric, linear)
    shape = quadric / (centre @ quadric @ centre - constant)
    if np.any(np.linalg.eigvalsh(shape) <= 0):
        raise CalibrationRefused(
            "the ellipsoid fit is not positive definite (readings too close to a plane): "
            "tilt the segment forward and sideways too", cause="degenerate-ellipsoid")
    inv_soft_iron = sqrtm(shape).real
    soft_iron = np.linalg.inv(inv_soft_iron) * scale0
    soft_iron = (soft_iron + soft_iron.T) / 2
    return centre * scale0 + centre0, soft_iron


def ellipsoid_calibration(mag: np.ndarray) -> Calibration:
    offset, soft_iron = fit_ellipsoid(mag)
    return Calibration("ellipsoid", offset, soft_iron, np.eye(3),
                       diagnostics={"model": "symmetric soft iron, Li & Griffiths 2004"})
