"""Frames and rotations (CONTRACTS.md section 1), on top of ``scipy.spatial.transform``.

Quaternions are Hamilton, stored ``w, x, y, z``, rotating body to world. Euler angles are
``R = Rz(yaw) Ry(pitch) Rx(roll)``. The paper's alignment angles are ``Rz(psi) Ry(theta)
Rz(phi)``.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.spatial.transform import Rotation


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrix ``[v x]``."""
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def rotation_from_wxyz(q: np.ndarray) -> Rotation:
    q = np.asarray(q, dtype=float)
    return Rotation.from_quat(q[..., [1, 2, 3, 0]])


def wxyz(rotation: Rotation) -> np.ndarray:
    """Quaternion(s) as ``w, x, y, z`` with ``w >= 0``."""
    q = rotation.as_quat()[..., [3, 0, 1, 2]]
    return q * np.where(q[..., :1] < 0, -1.0, 1.0)


def euler_deg(rotation: Rotation) -> np.ndarray:
    """Roll, pitch, yaw in degrees for ``R = Rz(yaw) Ry(pitch) Rx(roll)``."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # gimbal lock at pitch = +-90 deg
        return rotation.as_euler("ZYX", degrees=True)[..., ::-1]


def rotation_from_euler_deg(roll_pitch_yaw: np.ndarray) -> Rotation:
    return Rotation.from_euler("ZYX", np.asarray(roll_pitch_yaw)[..., ::-1], degrees=True)


def zyz_deg(alignment: np.ndarray) -> np.ndarray:
    """The paper's ``[psi, theta, phi]`` (degrees) with ``A = Rz(psi) Ry(theta) Rz(phi)``.

    Near ``theta = 0`` only ``psi + phi`` is defined (the paper's parametrisation is singular
    there); scipy then splits the sum arbitrarily, which is why magcal never estimates these
    angles directly.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        psi, theta, phi = Rotation.from_matrix(alignment).as_euler("ZYZ", degrees=True)
    # (psi, theta, phi) and (psi + 180, -theta, phi + 180) are the same rotation: report the
    # one closest to identity, as the paper's "slight misalignment" angles are.
    if abs(psi) > 90:
        psi, theta, phi = psi - np.copysign(180, psi), -theta, phi - np.copysign(180, phi)
    return np.array([psi, theta, phi])



def zyz_sigma_deg(alignment: np.ndarray, cov_rotvec: np.ndarray) -> np.ndarray:
    """1-sigma of the paper's Z-Y-Z angles for an alignment known to a rotation-vector
    covariance ``cov_rotvec`` (rad^2, right-multiplied: ``A exp([d x])``), by a numerical
    Jacobian. Huge near ``theta = 0``, which is the honest answer: there the angles are not
    separately determined."""
    base, eps = zyz_deg(alignment), 1e-6
    jac = np.empty((3, 3))
    for i in range(3):
        step = np.zeros(3)
        step[i] = eps
        moved = zyz_deg(alignment @ Rotation.from_rotvec(step).as_matrix())
        jac[:, i] = ((moved - base + 180) % 360 - 180) / eps
    return np.sqrt(np.diag(jac @ cov_rotvec @ jac.T))

def from_zyz_deg(psi_theta_phi: np.ndarray) -> np.ndarray:
    return Rotation.from_euler("ZYZ", psi_theta_phi, degrees=True).as_matrix()


def fibonacci_sphere(n: int) -> np.ndarray:
    """``n`` nearly uniformly spread unit vectors (the golden-spiral lattice)."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(1.0 - z * z)
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def angle_between_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle between row vectors, robust for tiny angles."""
    cross = np.linalg.norm(np.cross(a, b), axis=-1)
    dot = np.einsum("...i,...i", a, b)
    return np.degrees(np.arctan2(cross, dot))
