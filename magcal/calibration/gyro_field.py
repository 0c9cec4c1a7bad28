"""The field turning as the gyro says, over short windows: one system, solved for the gyro
bias before the paper's methods (:mod:`.gyro_bias`) and for the gyro's view of any
calibration (:mod:`.consistency`).

A body-frame field of constant world direction obeys ``dm/dt = -(w - b) x m``. Over a window
from ``t0`` to ``t1``, with ``Phi`` the rotation integrated from the measured rate, to first
order ``m(t1) - Phi m(t0) = -[m(t1) x] Psi b``, ``Psi`` the integral of the rotation from each
instant to ``t1`` (from the gyro alone). A field that is off by a first-order affine map,
``m = (I + K) m_true + c`` (a misalignment, a wrong soft iron or gain, a wrong offset), adds
``K m(t1) - Phi K m(t0) + (I - Phi) c``, and a magnetometer lag ``tau`` adds
``-tau (m'(t1) - Phi m'(t0))``: 16 unknowns (bias 3, K 9, c 3, lag 1), linear least squares
over the windows with weak priors for what the motion leaves undetermined, robust (Huber
weights per window), the field corrected by ``K, c`` and the gyro by ``b`` between rounds
(Gauss-Newton). ``trace K`` is pinned: it only rescales the field, whose size is no unknown.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..recording import Recording

HUBER = 2.0  # residual norm (in robust sigmas) beyond which a window is down-weighted
#: Prior 1-sigma of the unknowns the motion may leave undetermined: bias (rad/s), the
#: field's first-order distortion K and offset c (field units), lag (s).
PRIOR_SIGMA = (np.radians(10.0), 0.1, 0.3, 0.1)
N_UNKNOWNS = 16  # bias 3, K 9, c 3, lag 1
GROUPS = (3, 9, 3, 1)  # sizes of bias, K, c, lag in the unknowns


@dataclass(frozen=True)
class Windows:
    """How the recording is cut: windows of about ``length_s``, ``overlap`` of them starting
    within each window's length, and the variance factor of that overlap (a reading shared
    by windows enters several residuals)."""

    length_s: float
    overlap: int = 1
    variance_factor: float = 1.0


@dataclass(frozen=True)
class GyroFieldFit:
    """The solved system: the unit field is ``correction @ m + offset`` (``m`` the field
    given, up to its size), the gyro bias and the lag, the last round's covariance of the
    16 unknowns (bias, K, c, lag) and the residual statistics."""

    bias_rad_s: np.ndarray
    correction: np.ndarray
    offset: np.ndarray
    lag_s: float
    covariance: np.ndarray
    windows: int
    rounds: int
    windows_down_weighted: int
    residual_sigma: float
    first_rms: float  # RMS window residual before any correction (rad: unit field)


def window_ends(recording: Recording, windows: Windows) -> tuple[np.ndarray, np.ndarray]:
    """Start and stop samples of windows of about ``windows.length_s`` whose ends both hold
    a field reading (a lower-rate magnetometer leaves rows without one), ``overlap`` of them
    starting within each window's length: with overlap every reading is the end of one
    window and the start of another, where consecutive windows alone use two a window."""
    rows = np.flatnonzero(recording.has_field)
    if len(rows) < 2:
        return np.zeros(0, int), np.zeros(0, int)
    times = recording.time[rows]
    stop_at = np.searchsorted(times, times + windows.length_s)
    per_window = max(1, int(np.median(stop_at[stop_at < len(rows)] - np.flatnonzero(
        stop_at < len(rows)))) if np.any(stop_at < len(rows)) else 1)
    first = np.arange(0, len(rows), max(1, per_window // windows.overlap))
    first = first[stop_at[first] < len(rows)]
    return rows[first], rows[stop_at[first]]


def fit_gyro_field(recording: Recording, field: np.ndarray, windows: Windows,
                   ends: tuple[np.ndarray, np.ndarray], max_rounds: int,
                   settled: tuple[float, float, float, float]) -> GyroFieldFit:
    """Solve the windowed system (module text) for ``field`` (rows as the recording's, NaN
    where no field) over the windows ``ends``; a round whose step in each group (bias, K,
    c, lag) is below ``settled`` ends the rounds."""
    starts, stops = ends
    scale0 = np.nanmedian(np.linalg.norm(field, axis=1))
    m = field / scale0
    correction, offset = np.eye(3) / scale0, np.zeros(3)
    rates = 0.5 * (recording.gyr[1:] + recording.gyr[:-1])  # each interval's mean rate
    dt = np.diff(recording.time)
    tolerance = np.repeat(settled, GROUPS)
    bias, first_rms = np.zeros(3), None
    for rounds in range(1, max_rounds + 1):  # noqa: B007 - reported below
        phi, psi = _propagators(rates - bias, dt, starts, stops)
        jac, resid = _window_equations(m, recording.gyr - bias, phi, psi, starts, stops)
        if first_rms is None:
            first_rms = float(np.sqrt(np.mean(np.sum(resid ** 2, axis=1))))
        step, cov, weights, scale = _robust_solve(jac, resid)
        cov = windows.variance_factor * cov
        bias = bias + step[:3]
        undo = np.linalg.inv(np.eye(3) + step[3:12].reshape(3, 3))
        m = (m - step[12:15]) @ undo.T
        correction, offset = undo @ correction, undo @ (offset - step[12:15])
        if np.all(np.abs(step) < tolerance):
            break
    return GyroFieldFit(bias, correction, offset, float(step[15]), cov, len(starts), rounds,
                        int(np.sum(weights < 1.0)), float(scale), first_rms)


def _propagators(rates, dt, starts, stops):
    """Per window: ``Phi`` (field at the start -> field at the stop, the gyro's rotation
    reversed) and ``Psi = integral of Phi(t1, s) ds``, both (W, 3, 3)."""
    n_windows, longest = len(starts), int(np.max(stops - starts))
    phi = np.tile(np.eye(3), (n_windows, 1, 1))
    transposed_sum = np.zeros((n_windows, 3, 3))
    for j in range(longest):
        interval = starts + j  # interval (interval, interval + 1]
        active = interval < stops
        step_dt = np.where(active, dt[np.minimum(interval, len(dt) - 1)], 0.0)
        rotvec = -rates[np.minimum(interval, len(rates) - 1)] * step_dt[:, None]
        before = phi
        phi = Rotation.from_rotvec(rotvec).as_matrix() @ phi
        transposed_sum += 0.5 * step_dt[:, None, None] * (
            np.swapaxes(before, 1, 2) + np.swapaxes(phi, 1, 2))
    return phi, phi @ transposed_sum


def _window_equations(m, gyr, phi, psi, starts, stops):
    """Residuals ``m(t1) - Phi m(t0)`` (W, 3) and their Jacobian (W, 3, 16) in bias, K, c,
    lag."""
    m0, m1 = m[starts], m[stops]
    resid = m1 - np.einsum("wij,wj->wi", phi, m0)
    jac_bias = -np.einsum("wij,wjk->wik", _skew(m1), psi)
    eye = np.eye(3)[None, :, :, None]
    jac_k = (eye * m1[:, None, None, :] - phi[:, :, :, None] * m0[:, None, None, :])
    rate0, rate1 = -np.cross(gyr[starts], m0), -np.cross(gyr[stops], m1)  # dm/dt at the ends
    jac_lag = -(rate1 - np.einsum("wij,wj->wi", phi, rate0))
    jac_c = np.eye(3) - phi
    jac = np.concatenate([jac_bias, jac_k.reshape(len(m0), 3, 9), jac_c, jac_lag[:, :, None]],
                         axis=2)
    return jac, resid


def _robust_solve(jac, resid, rounds: int = 4):
    """Huber-weighted least squares with priors; step, covariance, window weights, scale."""
    prior = np.diag(np.repeat(PRIOR_SIGMA, GROUPS) ** -2.0)
    # K = s I only rescales the whole residual (the field's size is no unknown): pinned
    trace = np.zeros(N_UNKNOWNS)
    trace[[3, 7, 11]] = 1.0
    prior += np.outer(trace, trace) * 1e12
    flat_j, flat_r = jac.reshape(-1, jac.shape[2]), resid.ravel()
    weights, scale = np.ones(len(resid)), _robust_scale(flat_r)
    for _ in range(rounds):
        step, cov = _solve(flat_j, flat_r, np.repeat(weights, 3), prior, scale)
        after = flat_r - flat_j @ step
        scale = _robust_scale(after)
        norm = np.linalg.norm(after.reshape(-1, 3), axis=1) / (scale * np.sqrt(3.0))
        weights = np.minimum(1.0, HUBER / np.maximum(norm, 1e-12))
    step, cov = _solve(flat_j, flat_r, np.repeat(weights, 3), prior, scale)
    return step, cov, weights, scale


def _solve(jac, resid, row_weights, prior, scale):
    information = (jac.T * row_weights) @ jac / scale ** 2 + prior
    cov = np.linalg.inv(information)
    return cov @ ((jac.T * row_weights) @ resid / scale ** 2), cov


def _robust_scale(residuals: np.ndarray) -> float:
    return float(max(1.4826 * np.median(np.abs(residuals)), 1e-9))


def _skew(v: np.ndarray) -> np.ndarray:
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2], out[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    out[..., 1, 0], out[..., 2, 0], out[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return out
