"""Refined calibration: the general linear model, gyro bias and time lag, refined in batch.

The paper's model assumes a diagonal sensitivity, a bias-free gyro and simultaneous sampling;
body-worn units break all three (METHOD.md). This method estimates the general model of
CONTRACTS.md 1 through ``K = S A^T = T^-1`` (``M = K m + b``, ``|m| = 1``), the gyro bias
``bg`` and the magnetometer-to-gyro lag ``tau`` in two stages:

1. **Filter** (:func:`~._refined_kernel.filter_pass`): a 19-state EKF started from the
   ellipsoid fit, with exact discretisation ``exp(-Ts [w x])``, the process noise
   ``Q = Ts^2 [m x] Sigma_w [m x]^T`` and chi-square gating. It brings every parameter close
   enough for the batch stage to converge in a few Gauss-Newton steps.
2. **Batch maximum likelihood** over the whole recording (Kok & Schon 2016; Huang, Hendeby &
   Skog 2025 show a batch pass beats the filter). The recording is cut into windows of
   ``window_s`` seconds; in each, the field's body-frame direction at the first sample is a
   nuisance unit vector (two parameters) and the direction at later samples is predicted by
   integrating the bias-corrected gyro: ``m(t) = R(t)^T R(t0) m(t0)``. Residuals are measured
   minus predicted raw readings, weighted by the magnetometer noise. Why windows: the world
   field direction and the orientation then drop out, so no attitude has to be estimated, and
   the gyro's integrated noise stays small against the magnetometer noise (over ``window_s =
   2`` s a 0.01 rad/s gyro drifts ~0.1 deg; the magnetometer's 0.5 % noise is ~0.3 deg),
   which keeps the white-noise weighting near the likelihood's (see Uncertainty). The
   normal equations are solved with the windows eliminated by a Schur complement
   (16 global unknowns; memory and time linear in the recording length), with
   Levenberg-Marquardt damping.

Uncertainty of the global parameters: ``s^2 H_red^-1 + H_red^-1 C_gyro H_red^-1``, with
``H_red`` the Schur complement of ``J^T J`` (the window directions' uncertainty included),
``s^2`` the residual variance per degree of freedom, and ``C_gyro`` the gyro noise's share:
its random walk of the predicted direction is small per sample but common to all later
samples of a window, so it does not average down like the magnetometer noise; leaving it out
made the covariance ~1.5x optimistic at the default noise levels, and ~7x at 4x the gyro
noise. The weights stay white (the estimate is unchanged); the covariance is the sandwich of
that estimator under the correlated residuals. ``S`` and ``A`` come from the polar
decomposition ``K = S A^T`` (``S`` symmetric positive definite, ``A`` a rotation), their
1-sigma by propagating the covariance.

Disturbances: samples whose calibrated field norm jumps away from the room's (the ellipsoid
fit's view) are left out before both stages; the filter gates innovation outliers; the batch
stage rejects samples whose residual fails a chi-square test and re-solves until the rejected
set is stable. A field that changes direction but not norm (a dip-angle jump) shows up as a
residual outlier, since the gyro predicts the direction. All are counted in the diagnostics.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..errors import CalibrationRefused
from ..geometry import zyz_sigma_deg
from ..recording import Recording
from . import _refined_kernel as kernel
from .ellipsoid import ellipsoid_calibration
from .gating import chi2_quantile
from .kondo import estimate_mag_noise
from .model import Calibration

#: Names of the global parameters, in the kernels' order (the covariance's rows).
PARAMETER_NAMES = ([f"K{i}{j}" for i in range(3) for j in range(3)]
                   + ["bx", "by", "bz", "bgx", "bgy", "bgz", "tau"])


@dataclass(frozen=True)
class RefinedSettings:
    """Noise models and iteration limits (documented defaults).

    ``gyro_noise`` (rad/s per sample, 1 sigma) and ``mag_noise`` (raw units) are estimated
    from the recording's second differences when ``None``; ``bias_walk`` (rad/s per sqrt(s))
    lets the filter's bias move.
    """

    gyro_noise: float | None = None
    bias_walk: float = 1e-4
    mag_noise: float | None = None
    norm_noise: float = 0.01
    filter_passes: int = 2
    gate_probability: float = 1 - 1e-5
    window_s: float = 2.0
    max_iterations: int = 40
    outlier_probability: float = 1 - 1e-4
    max_outlier_rounds: int = 4
    outlier_margin_s: float = 0.05  # also drop this much around a rejected stretch
    norm_jump_min: float = 0.05  # a field norm this far (fraction) from the room's is foreign
    norm_jump_sigma: float = 6.0
    init_bias_sigma_deg_s: float = 1.0
    init_lag_sigma_s: float = 0.02


def run_refined(recording: Recording, settings: RefinedSettings = RefinedSettings(),
                start: Calibration | None = None) -> Calibration:
    """``start``: the ellipsoid fit of ``recording.mag`` when the caller already has it."""
    gyr = np.ascontiguousarray(recording.gyr)
    mag = np.ascontiguousarray(recording.mag)
    dt = np.concatenate([[0.0], np.diff(recording.time)])
    mag_noise = _noise(settings.mag_noise, mag)
    gyro_noise = _noise(settings.gyro_noise, gyr)
    start = start or ellipsoid_calibration(mag)
    room = _room_field(start.apply(mag), settings)  # False too where there is no field
    params, n_gated = _filter_stage(gyr, mag, dt, room, start, mag_noise, gyro_noise, settings)
    params, cov, batch = _batch_stage(gyr, mag, dt, room, params, mag_noise, gyro_noise,
                                      settings, int(round(settings.window_s * recording.rate_hz)))
    rejected = {"field_norm": int(np.sum(recording.has_field & ~room)),
                "residual_outliers": batch.pop("outliers"),
                "filter_gated": int(n_gated)}
    return _result(params, cov, batch, rejected, mag_noise, gyro_noise, settings)


def _noise(setting: float | None, signal: np.ndarray) -> np.ndarray:
    """Per-axis 1-sigma noise: the setting, or estimated from second differences."""
    return np.full(3, setting) if setting else estimate_mag_noise(signal)


def _room_field(m: np.ndarray, settings: RefinedSettings) -> np.ndarray:
    """Samples whose field norm is the room's (robust centre and spread of ``|m|``); rows
    without a field sample (NaN) are not."""
    norm = np.linalg.norm(m, axis=1)
    centre = np.nanmedian(norm)
    spread = 1.4826 * np.nanmedian(np.abs(norm - centre))
    limit = max(settings.norm_jump_sigma * spread, settings.norm_jump_min * centre)
    return np.abs(norm - centre) <= limit


def _filter_stage(gyr, mag, dt, use, start: Calibration, mag_noise, gyro_noise, settings):
    """EKF passes from the ellipsoid fit; returns the global parameters and gated count."""
    k0 = start.soft_iron @ start.alignment.T
    scale = float(np.mean(np.abs(np.diag(k0))))
    params = np.concatenate([k0.ravel(), start.offset, np.zeros(4)])
    sigma0 = np.concatenate([np.full(9, 0.05 * scale), np.full(3, 0.05 * scale),
                             np.full(3, np.radians(settings.init_bias_sigma_deg_s)),
                             [settings.init_lag_sigma_s]])
    p_params = np.diag(sigma0 ** 2)
    gate = np.inf
    for _ in range(settings.filter_passes):
        first = int(np.argmax(use))
        m0 = np.linalg.solve(params[:9].reshape(3, 3), mag[first] - params[9:12])
        x0 = np.concatenate([m0 / np.linalg.norm(m0), params])
        p0 = np.zeros((kernel.N_FILTER, kernel.N_FILTER))
        p0[:3, :3] = np.eye(3) * 0.1 ** 2
        p0[3:, 3:] = p_params
        x, p, n_gated, status, at = kernel.filter_pass(
            gyr, mag, dt, use, x0, p0, float(np.mean(gyro_noise ** 2)), settings.bias_walk ** 2,
            mag_noise ** 2, settings.norm_noise ** 2, gate)
        if status != kernel.OK:
            raise CalibrationRefused(
                f"the refined method's filter diverged at sample {at}: check that the "
                "recording is a calibration motion of one unit", cause="non-finite-state")
        params = x[3:].copy()
        # the next pass restarts from these estimates, its prior widened but never wider
        # than the first pass's
        p_params = np.diag(np.minimum(np.diag(p[3:, 3:]) * 100.0, sigma0 ** 2))
        gate = chi2_quantile(settings.gate_probability, 4)
    return params, n_gated


class _Problem:
    """The batch problem's fixed data: windows, their direction parametrisation, weights."""

    def __init__(self, gyr, mag, dt, mag_noise, window: int):
        self.gyr, self.mag, self.dt = gyr, mag, dt
        self.inv_sigma = 1.0 / mag_noise
        n = len(mag)
        # each window starts on a field sample (its direction is centred on that reading)
        with_field = np.flatnonzero(np.isfinite(mag).all(axis=1))
        starts = np.searchsorted(with_field, np.arange(with_field[0], n, max(window, 2)))
        self.window_start = np.unique(np.append(with_field[starts[starts < len(with_field)]],
                                                n))
        self.n_windows = len(self.window_start) - 1
        self.directions = np.zeros((self.n_windows, 3))

    def centre_windows(self, params: np.ndarray) -> None:
        """Direction parametrisation ``normalise(c + E u)`` around each window's first
        calibrated reading (``E`` spans the plane orthogonal to ``c``)."""
        kmat, b = params[:9].reshape(3, 3), params[9:12]
        first = self.mag[self.window_start[:-1]]
        c = np.linalg.solve(kmat, (first - b).T).T
        self.centres = c / np.linalg.norm(c, axis=1, keepdims=True)
        helper = np.eye(3)[np.argmin(np.abs(self.centres), axis=1)]
        e1 = np.cross(self.centres, helper)
        e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
        e2 = np.cross(self.centres, e1)
        self.bases = np.ascontiguousarray(np.stack([e1, e2], axis=2))

    def evaluate(self, params, weight, gyro_var=None):
        gyro_var = np.zeros(3) if gyro_var is None else gyro_var
        return kernel.batch_normal_equations(
            self.gyr, self.mag, self.dt, weight, self.inv_sigma, self.window_start, params,
            self.centres, self.bases, self.directions, gyro_var)


def _reduced_system(blocks, damping: float, prior: float = 1e-9):
    """Eliminate the window directions: the global step's system and the back-substitution."""
    _, h_gg, g_g, h_gw, h_ww, g_w, _ = blocks
    trace = np.trace(h_ww, axis1=1, axis2=2)[:, None, None]
    h_ww = h_ww + np.eye(2) * (prior + damping * trace / 2)
    h_ww_inv = np.linalg.inv(h_ww)
    coupling = h_gw @ h_ww_inv  # (W, 16, 2)
    h_red = h_gg + damping * np.diag(np.diag(h_gg)) - np.einsum("wij,wkj->ik", coupling, h_gw)
    g_red = g_g - np.einsum("wij,wj->i", coupling, g_w)
    return h_red, g_red, h_ww_inv


def _scaled_solve(h, g):
    d = 1.0 / np.sqrt(np.diag(h))
    return d * np.linalg.solve(h * np.outer(d, d), g * d)


def _gauss_newton(problem: _Problem, params, weight, settings):
    """Levenberg-Marquardt on the reduced system; returns params, blocks, iterations."""
    blocks = problem.evaluate(params, weight)
    cost = float(np.sum(blocks[0] ** 2))
    damping = 1e-4
    for iteration in range(1, settings.max_iterations + 1):  # noqa: B007 - returned below
        h_red, g_red, h_ww_inv = _reduced_system(blocks, damping)
        step_g = -_scaled_solve(h_red, g_red)
        step_w = -np.einsum("wij,wj->wi", h_ww_inv,
                            blocks[5] + np.einsum("wki,k->wi", blocks[3], step_g))
        trial = params + np.concatenate([step_g, step_w.ravel()])
        trial_blocks = problem.evaluate(trial, weight)
        trial_cost = float(np.sum(trial_blocks[0] ** 2))
        if trial_cost < cost:
            converged = cost - trial_cost < 1e-7 * cost  # far below one unit of chi-square
            params, blocks, cost = trial, trial_blocks, trial_cost
            damping = max(damping / 5.0, 1e-12)
            if converged:
                break
        else:
            damping *= 10.0
            if damping > 1e6:
                break
    return params, blocks, iteration


def _batch_stage(gyr, mag, dt, room, global0, mag_noise, gyro_noise, settings, window: int):
    problem = _Problem(gyr, mag, dt, mag_noise, window)
    problem.centre_windows(global0)
    params = np.concatenate([global0, np.zeros(2 * problem.n_windows)])
    weight = room.astype(float)
    gate = chi2_quantile(settings.outlier_probability, 3)
    from scipy.ndimage import binary_dilation  # here: imported only when this method runs

    margin = max(1, int(round(settings.outlier_margin_s / np.median(dt[1:]))))
    total_iterations = 0
    for _ in range(settings.max_outlier_rounds):
        params, blocks, iterations = _gauss_newton(problem, params, weight, settings)
        total_iterations += iterations
        residual_sq = np.sum(blocks[0] ** 2, axis=1)
        dof = 3 * np.count_nonzero(weight) - params.shape[0]
        variance = float(np.sum(residual_sq) / dof)
        outlier = binary_dilation(residual_sq / variance > gate, iterations=margin)
        new_weight = (room & ~outlier).astype(float)
        if np.array_equal(new_weight, weight):
            break
        weight = new_weight
    cov = _covariance(problem.evaluate(params, weight, gyro_noise ** 2), variance)
    info = {"iterations": total_iterations, "windows": problem.n_windows,
            "residual_sigma_scale": float(np.sqrt(variance)),
            "outliers": int(np.sum(room & (weight == 0.0))),
            "samples_used": int(np.count_nonzero(weight))}
    return params[:kernel.N_GLOBAL], cov, info


def _covariance(blocks, variance: float) -> np.ndarray:
    """Covariance of the global parameters: the magnetometer noise through the Schur
    complement, plus the gyro noise's random walk of the predicted directions (the
    sandwich ``H_red^-1 C_gyro H_red^-1``; the residuals' weights ignore it)."""
    h_red, _, _ = _reduced_system(blocks, 0.0)
    d = 1.0 / np.sqrt(np.diag(h_red))
    h_red_inv = np.outer(d, d) * np.linalg.inv(h_red * np.outer(d, d))
    return variance * h_red_inv + h_red_inv @ blocks[6] @ h_red_inv


def split_correction(kmat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``K = S A^T`` with ``S`` symmetric positive definite and ``A`` a rotation."""
    from scipy.linalg import polar

    unitary, soft_iron = polar(kmat, side="left")
    if np.linalg.det(unitary) < 0:
        raise CalibrationRefused(
            "the refined estimate is mirrored (negative determinant): check the "
            "magnetometer axes of the recording", cause="nonphysical-sensitivity")
    return soft_iron, unitary.T


def _profile_uncertainty(params: np.ndarray, cov: np.ndarray) -> dict:
    """1-sigma of S, A (rotation vector), b, gyro bias and lag, by linear propagation."""
    from scipy.spatial.transform import Rotation

    kmat = params[:9].reshape(3, 3)
    soft_iron, alignment = split_correction(kmat)
    eps = 1e-7 * np.abs(kmat).max()
    jac = np.zeros((12, 9))
    for i in range(9):
        d = np.zeros(9)
        d[i] = eps
        s2, a2 = split_correction(kmat + d.reshape(3, 3))
        jac[:9, i] = (s2 - soft_iron).ravel() / eps
        jac[9:, i] = Rotation.from_matrix(alignment.T @ a2).as_rotvec() / eps
    cov_sa = jac @ cov[:9, :9] @ jac.T
    sigma = np.sqrt(np.diag(cov))
    return {"soft_iron": np.sqrt(np.diag(cov_sa[:9, :9])).reshape(3, 3).tolist(),
            "sensitivity": np.sqrt(np.diag(cov_sa[:9, :9]))[[0, 4, 8]].tolist(),
            "alignment_rotvec_deg": np.degrees(np.sqrt(np.diag(cov_sa[9:, 9:]))).tolist(),
            "alignment_zyz_deg": zyz_sigma_deg(alignment, cov_sa[9:, 9:]).tolist(),
            "offset": sigma[9:12].tolist(),
            "gyro_bias_deg_s": np.degrees(sigma[12:15]).tolist(),
            "gyro_bias_rad_s": sigma[12:15].tolist(),
            "time_offset_s": float(sigma[15])}


def _result(params, cov, batch, rejected, mag_noise, gyro_noise, settings) -> Calibration:
    soft_iron, alignment = split_correction(params[:9].reshape(3, 3))
    rejected["total"] = int(sum(rejected.values()))
    return Calibration(
        method="refined", offset=params[9:12], soft_iron=soft_iron, alignment=alignment,
        uncertainty=_profile_uncertainty(params, cov),
        gyro_bias_rad_s=params[12:15].copy(), time_offset_s=float(params[15]),
        diagnostics={"gyro_bias_rad_s": params[12:15].tolist(),
                     "time_offset_s": float(params[15]),
                     "parameters": dict(zip(PARAMETER_NAMES, params.tolist(), strict=False)),
                     "parameter_covariance": cov.tolist(), "batch": batch,
                     "rejected_samples": rejected, "mag_noise": mag_noise.tolist(),
                     "gyro_noise": gyro_noise.tolist(),
                     "settings": asdict(settings)})
