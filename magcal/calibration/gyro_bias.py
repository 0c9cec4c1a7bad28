"""The gyro bias, estimated before the paper's methods (which model none; beyond the paper).

A MEMS gyro reads its bias (0.5-2 deg/s is ordinary for phone and low-cost units) on top of
the rate. Methods 1 and 2 propagate the field with the raw rate, so a bias turns their
predicted field away from the readings: they wander, diverge or end degrees off. The bias is
estimated here and subtracted from the gyro before they run:

- **Still stretches** (:func:`still_samples`): windows of ``STILL_WINDOW_S`` where the gyro,
  the accelerometer and the magnetometer all vary by no more than their noise. There the gyro
  reads its bias; the mean over them is precise but blind to a slow steady turn.
- **The motion itself** (:func:`motion_bias`): the calibrated field must turn as the
  bias-corrected gyro says, ``dm/dt = -(w - b) x m``. Over a window of ``WINDOW_S`` from
  ``t0`` to ``t1``, with ``Phi`` the rotation integrated from the measured rate, to first order
  ``m(t1) - Phi m(t0) = -[m(t1) x] Psi b``, ``Psi`` the integral of the rotation from each
  instant to ``t1`` (from the gyro alone): linear least squares in ``b``. The ellipsoid start
  leaves the field rotated (misalignment), distorted (soft iron) and, from a motion that
  covers part of the sphere only, off centre (10-20 deg off on short swings): a general
  first-order correction ``m_start = (I + K) m + c`` adds ``K m(t1) - Phi K m(t0) +
  (I - Phi) c``, and a magnetometer lag ``tau`` adds ``-tau (m'(t1) - Phi m'(t0))``; all are
  estimated with ``b`` (16 unknowns, weak priors for what the motion leaves undetermined),
  robustly (Huber weights per window), and the field corrected by ``K, c`` and the gyro by
  ``b`` between rounds (Gauss-Newton) until the bias settles.
- **Both**: the two estimates combined by their covariances. When they disagree beyond
  chance the still stretches are kept alone: their error is bounded by the stillness test
  (a turn the magnetometer cannot see within its noise), the motion's by nothing.

The lag found with it, when beyond ``LAG_SIGNIFICANT`` of its sigmas, is applied too
(:meth:`GyroBias.removed_from` shifts the gyro by it):
interpolated phone magnetometers are 3-35 ms off the gyro, which the paper's model cannot
represent either (on distorted copies of the Nexus 5 recordings, ~30 ms behind, method 2 as
printed was 1.4-3.6 deg above its model's floor, now at most 0.16; ``bench_gyro_bias.py``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from ..recording import Recording
from .kondo import estimate_mag_noise
from .model import Calibration

STILL_WINDOW_S = 0.5
STILL_NOISE_FACTOR = 3.0  # a still window's spread is within this many noise sigmas
MIN_STILL_S = 1.0  # still stretches shorter than this in total are not used
STILL_FLOOR_RAD_S = np.radians(0.02)  # what hand tremor or a creeping turn may add (1 sigma)
WINDOW_S = 0.5
OVERLAP = 8  # windows starting within one window's length
#: Variance factor for the overlap: a reading shared by two windows enters both residuals.
OVERLAP_VARIANCE = 2.0
LAG_SIGNIFICANT = 3.0  # a lag is applied when beyond this many of its sigmas
MAX_ROUNDS = 8
SETTLED_RAD_S = np.radians(0.002)  # a round that moves the bias less than this ends them
HUBER = 2.0  # residual norm (in robust sigmas) beyond which a window is down-weighted
#: Prior 1-sigma of the unknowns the motion may leave undetermined: bias (rad/s), the
#: start's first-order distortion K and offset c (field units), lag (s).
PRIOR_SIGMA = (np.radians(10.0), 0.1, 0.3, 0.1)
N_UNKNOWNS = 16  # bias 3, K 9, c 3, lag 1
CONSISTENT_CHI2 = 16.3  # chi-square, 3 dof, p = 0.001


@dataclass(frozen=True)
class GyroBias:
    """A gyro bias estimate (rad/s, body frame) with its 1-sigma and where it came from, and
    the magnetometer's lag behind the gyro (s; from the motion, else 0)."""

    rad_s: np.ndarray
    sigma_rad_s: np.ndarray
    source: str  # "still", "motion", "still and motion"; "none" (too short for either)
    still_s: float = 0.0
    lag_s: float = 0.0
    lag_sigma_s: float = 0.0
    diagnostics: dict = field(default_factory=dict)

    def removed_from(self, recording: Recording) -> Recording:
        """The recording with this bias subtracted from its gyro, and the gyro delayed by the
        lag so that it turns with the magnetometer (a copy)."""
        out = recording.slice(0)
        t = recording.time
        out.gyr = np.column_stack([np.interp(t - self.lag_s, t, axis)
                                   for axis in recording.gyr.T]) - self.rad_s
        return out


def still_samples(recording: Recording) -> np.ndarray:
    """Samples in windows where gyro, accelerometer and field vary within their noise."""
    n = len(recording)
    length = max(5, int(round(STILL_WINDOW_S * recording.rate_hz)))
    still = np.zeros(n, dtype=bool)
    if n < length:
        return still
    field_rows = recording.has_field
    signals = [(recording.gyr, np.ones(n, bool)), (recording.acc, np.ones(n, bool)),
               (recording.mag, field_rows)]
    limits = [STILL_NOISE_FACTOR * estimate_mag_noise(s[rows]) for s, rows in signals]
    for start in range(0, n - length + 1, length):
        window = slice(start, start + length)
        still[window] = all(
            np.all(np.std(s[window][rows[window]], axis=0) <= limit)
            for (s, rows), limit in zip(signals, limits, strict=True)
            if np.count_nonzero(rows[window]) >= 3)
    return still


def still_bias(recording: Recording, still: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Mean gyro over the still samples and its covariance; None when too little is still."""
    if np.count_nonzero(still) * recording.sample_period < MIN_STILL_S:
        return None
    rates = recording.gyr[still]
    variance = np.var(rates, axis=0) / len(rates) + STILL_FLOOR_RAD_S ** 2
    return rates.mean(axis=0), np.diag(variance)


def estimate_gyro_bias(recording: Recording, start: Calibration,
                       still: np.ndarray | None = None) -> GyroBias:
    """The bias from the still stretches and the motion (``start``: the ellipsoid fit)."""
    still = still_samples(recording) if still is None else still
    still_s = float(np.count_nonzero(still) * recording.sample_period)
    at_rest = still_bias(recording, still)
    moving, info = motion_bias(recording, start)
    lag = (info.get("lag_s", 0.0), info.get("lag_sigma_s", 0.0))
    if abs(lag[0]) <= LAG_SIGNIFICANT * lag[1]:
        lag = (0.0, lag[1])  # not resolved: the recording's own timing is kept
    if at_rest is None and moving is None:  # too short for either: nothing is removed
        return GyroBias(np.zeros(3), np.full(3, PRIOR_SIGMA[0]), "none", still_s, 0.0, 0.0, info)
    if at_rest is None:
        return _bias(moving, "motion", still_s, lag, info)
    if moving is None:
        return _bias(at_rest, "still", still_s, lag, info)
    difference = at_rest[0] - moving[0]
    info["still_vs_motion_chi2"] = float(
        difference @ np.linalg.solve(at_rest[1] + moving[1], difference))
    if info["still_vs_motion_chi2"] > CONSISTENT_CHI2:
        return _bias(at_rest, "still", still_s, lag, info)
    information = np.linalg.inv(at_rest[1]) + np.linalg.inv(moving[1])
    cov = np.linalg.inv(information)
    value = cov @ (np.linalg.solve(at_rest[1], at_rest[0]) + np.linalg.solve(moving[1], moving[0]))
    return _bias((value, cov), "still and motion", still_s, lag, info)


def _bias(estimate, source, still_s, lag, info) -> GyroBias:
    value, cov = estimate
    return GyroBias(np.asarray(value, float), np.sqrt(np.diag(cov)), source, still_s,
                    float(lag[0]), float(lag[1]), info)


def motion_bias(recording: Recording, start: Calibration
                ) -> tuple[tuple[np.ndarray, np.ndarray] | None, dict]:
    """Bias and covariance from the field turning as the gyro says (see the module text);
    None when the recording has fewer than three windows. The info holds the lag found
    with it (``lag_s``, ``lag_sigma_s``) and the robust fit's numbers."""
    starts, stops = _windows(recording)
    if len(starts) < 3 * OVERLAP:
        return None, {"windows": len(starts)}
    m = start.apply(recording.mag)
    m /= np.nanmedian(np.linalg.norm(m, axis=1))
    rates = 0.5 * (recording.gyr[1:] + recording.gyr[:-1])  # each interval's mean rate
    dt = np.diff(recording.time)
    bias = np.zeros(3)
    for rounds in range(1, MAX_ROUNDS + 1):  # noqa: B007 - reported below
        phi, psi = _propagators(rates - bias, dt, starts, stops)
        jac, resid = _window_equations(m, recording.gyr - bias, phi, psi, starts, stops)
        step, cov, weights, scale = _robust_solve(jac, resid)
        bias = bias + step[:3]
        m = (m - step[12:15]) @ np.linalg.inv(np.eye(3) + step[3:12].reshape(3, 3)).T
        if np.max(np.abs(step[:3])) < SETTLED_RAD_S:
            break
    info = {"windows": len(starts), "rounds": rounds,
            "windows_down_weighted": int(np.sum(weights < 1.0)),
            "residual_sigma": float(scale), "lag_s": float(step[15]),
            "lag_sigma_s": float(np.sqrt(cov[15, 15]))}
    return (bias, cov[:3, :3]), info


def _windows(recording: Recording) -> tuple[np.ndarray, np.ndarray]:
    """Start and stop samples of windows of about ``WINDOW_S`` whose ends both hold a field
    reading (a lower-rate magnetometer leaves rows without one), ``OVERLAP`` of them
    starting within each window's length: every reading is the end of one window and the
    start of another, where consecutive windows alone would use two readings a window."""
    rows = np.flatnonzero(recording.has_field)
    if len(rows) < 2:
        return np.zeros(0, int), np.zeros(0, int)
    times = recording.time[rows]
    stop_at = np.searchsorted(times, times + WINDOW_S)
    per_window = max(1, int(np.median(stop_at[stop_at < len(rows)] - np.flatnonzero(
        stop_at < len(rows)))) if np.any(stop_at < len(rows)) else 1)
    first = np.arange(0, len(rows), max(1, per_window // OVERLAP))
    first = first[stop_at[first] < len(rows)]
    return rows[first], rows[stop_at[first]]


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
    prior = np.diag(np.repeat(PRIOR_SIGMA, (3, 9, 3, 1)) ** -2.0)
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
    return step, OVERLAP_VARIANCE * cov, weights, scale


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
