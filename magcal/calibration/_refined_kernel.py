"""Compiled loops of the refined calibration (:mod:`magcal.calibration.refined`).

Both stages share one measurement model. With ``K = S A^T = T^-1`` (raw units per unit field,
so that ``M = K m + b``), gyro bias ``bg`` and the magnetometer lag ``tau`` (the magnetometer
samples the field as it was ``tau`` seconds earlier):

    m(t_k) = exp(-Ts [w_k x]) m(t_{k-1}),   w_k = (gyr_{k-1} + gyr_k) / 2 - bg
    M_k    = K exp(tau [v_k x]) m(t_k) + b + noise,   v_k = rate at t_k - tau / 2

(``v_k`` from the gyro and its slope: the lagged direction is then second-order accurate,
which matters at 10 ms lag and several rad/s^2 of angular acceleration.)

- :func:`filter_pass`: one EKF pass, state ``[m (3), K (9, row-major), b, bg, tau]`` (19),
  process noise ``Q = Ts^2 [m x] Sigma_w [m x]^T`` (gyro noise moves the field direction
  sideways only), Joseph update, ``|m|^2 = 1`` pseudo-measurement, chi-square gate.
- :func:`batch_normal_equations`: the batch stage's residuals and Gauss-Newton normal
  equations, the per-window field directions kept as separate blocks (Schur complement).
"""

from __future__ import annotations

import numpy as np

from .._jit import njit
from ._ekf_kernel import _skew, exp_so3

N_GLOBAL = 16  # K (9), b (3), bg (3), tau (1)
N_FILTER = 3 + N_GLOBAL
OK, NOT_FINITE = 0, 1


@njit(cache=True)
def _lag_rate(gyr, dt, k, bg, tau):
    """Mean rate over the lag ``[t_k - tau, t_k]`` and ``d(tau * rate) / d tau``."""
    slope = np.zeros(3)
    if k > 0:
        slope = (gyr[k] - gyr[k - 1]) / dt[k]
    rate = gyr[k] - bg - 0.5 * tau * slope
    return rate, rate - 0.5 * tau * slope


@njit(cache=True, nogil=True, aot=(
    "Tuple((f8[::1], f8[:, ::1], i8, i8, i8))"
    "(f8[:, ::1], f8[:, ::1], f8[::1], b1[::1], f8[::1], f8[:, ::1], f8, f8, f8[::1], f8, f8)"))
def filter_pass(gyr, mag, dt, use, x0, p0, gyro_var, bias_walk_var, r_mag, r_norm, gate_nis):
    """Samples with ``use[k]`` false are predicted through, not measured.

    Returns ``(x, P, n_gated, status, index)``."""
    n = gyr.shape[0]
    x = x0.copy()
    p = p0.copy()
    eye = np.eye(N_FILTER)
    r = np.zeros((4, 4))
    for i in range(3):
        r[i, i] = r_mag[i]
    r[3, 3] = r_norm
    n_gated = 0
    for k in range(n):
        bg = x[15:18]
        if k > 0:
            w = 0.5 * (gyr[k - 1] + gyr[k]) - bg
            m = x[:3].copy()
            step = exp_so3(-dt[k] * w)
            x[:3] = step @ m
            f = eye.copy()
            f[:3, :3] = step
            f[:3, 15:18] = -dt[k] * _skew(x[:3])
            p = f @ p @ f.T
            sk = _skew(x[:3])
            p[:3, :3] += dt[k] ** 2 * gyro_var * (sk @ sk.T)
            for i in range(15, 18):
                p[i, i] += bias_walk_var * dt[k]
        if not use[k]:
            continue
        m = x[:3]
        tau = x[18]
        rate, d_lag = _lag_rate(gyr, dt, k, bg, tau)
        seen = exp_so3(tau * rate) @ m
        kmat = x[3:12].reshape(3, 3)
        h = np.zeros((4, N_FILTER))
        h[:3, :3] = kmat @ (np.eye(3) + tau * _skew(rate))
        for i in range(3):
            for j in range(3):
                h[i, 3 + 3 * i + j] = seen[j]
            h[i, 12 + i] = 1.0
        h[:3, 15:18] = tau * (kmat @ _skew(seen))
        h[:3, 18] = kmat @ np.cross(d_lag, seen)
        h[3, :3] = 2.0 * m
        innovation = np.empty(4)
        innovation[:3] = mag[k] - (kmat @ seen + x[12:15])
        innovation[3] = 1.0 - (m[0] ** 2 + m[1] ** 2 + m[2] ** 2)
        pht = p @ h.T
        s_inv = np.linalg.inv(h @ pht + r)
        if innovation @ s_inv @ innovation > gate_nis:
            n_gated += 1
            continue
        gain = pht @ s_inv
        x += gain @ innovation
        joseph = eye - gain @ h
        p = joseph @ p @ joseph.T + gain @ r @ gain.T
        p = 0.5 * (p + p.T)
        for i in range(N_FILTER):
            if not (np.isfinite(x[i]) and p[i, i] > 0.0):
                return x, p, n_gated, NOT_FINITE, k
    return x, p, n_gated, OK, n


@njit(cache=True, nogil=True, aot=(
    "Tuple((f8[:, ::1], f8[:, ::1], f8[::1], f8[:, :, ::1], f8[:, :, ::1], f8[:, ::1],"
    " f8[:, ::1]))"
    "(f8[:, ::1], f8[:, ::1], f8[::1], f8[::1], f8[::1], i8[::1], f8[::1], f8[:, :],"
    " f8[:, :, ::1], f8[:, ::1], f8[::1])"))
def batch_normal_equations(gyr, mag, dt, weight, inv_sigma, window_start, params, centres,
                           bases, directions, gyro_var):
    """Residuals and normal-equation blocks of the batch problem at ``params``.

    ``params = [K (9), b (3), bg (3), tau (1), u (2 per window)]``; window ``w`` starts at
    sample ``window_start[w]`` (the last entry is ``n``) with field direction
    ``normalise(centres[w] + bases[w] @ u_w)`` in the body frame at its first sample.
    Residuals are ``weight * (M - K m_seen - b) / sigma`` per axis.

    Returns ``(residuals (n, 3), H_gg, g_g, H_gw (W, 16, 2), H_ww (W, 2, 2), g_w (W, 2),
    C_gyro (16, 16))`` with ``H = J^T J``, ``g = J^T r`` (``J`` the Jacobian of the residuals).

    ``C_gyro`` is what the gyro's white noise (variance ``gyro_var`` per axis, zero to skip)
    adds to ``J^T Cov(r) J`` after the window directions are eliminated: the noise drives a
    random walk of the predicted direction, so it moves every later residual of its window
    together. With ``c_k`` the sensitivity of ``J^T r`` to the mean rate ``w_k`` of step ``k``
    (a backward sum over the window, like ``dm_dbg`` forward) reduced by the window's Schur
    complement, a gyro sample enters two steps by halves: ``C_gyro = sum_j a_j Sigma_w
    a_j^T``, ``a_j = (c_j + c_{j+1}) / 2``. The global covariance of the estimate is then
    ``H_red^-1 (H_red + C_gyro) H_red^-1`` (residuals in units of the magnetometer noise).
    """
    n_win = window_start.shape[0] - 1
    kmat = params[:9].reshape(3, 3)
    b, bg, tau = params[9:12], params[12:15], params[15]
    residuals = np.zeros((mag.shape[0], 3))
    h_gg = np.zeros((N_GLOBAL, N_GLOBAL))
    g_g = np.zeros(N_GLOBAL)
    h_gw = np.zeros((n_win, N_GLOBAL, 2))
    h_ww = np.zeros((n_win, 2, 2))
    g_w = np.zeros((n_win, 2))
    jg = np.zeros((3, N_GLOBAL))
    with_gyro = gyro_var.max() > 0.0
    c_gyro = np.zeros((N_GLOBAL, N_GLOBAL))
    longest = np.max(window_start[1:] - window_start[:-1]) if with_gyro else 0
    # per sample of the current window: the step into it, J^T dr/dm, and dm/dw of that step
    steps = np.zeros((longest + 1, 3, 3))
    jt_dm = np.zeros((longest + 1, N_GLOBAL + 2, 3))
    dm_dw = np.zeros((longest + 1, 3, 3))
    for w in range(n_win):
        raw = centres[w] + bases[w] @ params[N_GLOBAL + 2 * w:N_GLOBAL + 2 * w + 2]
        norm = np.sqrt(raw @ raw)
        m = raw / norm
        dm_du = (np.eye(3) - np.outer(m, m)) @ bases[w] / norm
        directions[w] = m
        dm_dbg = np.zeros((3, 3))
        for k in range(window_start[w], window_start[w + 1]):
            i_win = k - window_start[w]
            if k > window_start[w]:
                step = exp_so3(-dt[k] * (0.5 * (gyr[k - 1] + gyr[k]) - bg))
                m = step @ m
                dm_du = step @ dm_du
                dm_dbg = step @ dm_dbg - dt[k] * _skew(m)
                if with_gyro:
                    steps[i_win] = step
                    dm_dw[i_win] = -dt[k] * _skew(m)
            if with_gyro:
                jt_dm[i_win] = 0.0
            if weight[k] == 0.0:
                continue
            rate, d_lag = _lag_rate(gyr, dt, k, bg, tau)
            seen = exp_so3(tau * rate) @ m
            lag = np.eye(3) + tau * _skew(rate)
            scale = weight[k] * inv_sigma
            r = (mag[k] - kmat @ seen - b) * scale
            residuals[k] = r
            # d(residual) = -scale * d(prediction)
            for i in range(3):
                for j in range(3):
                    jg[i, 3 * i + j] = -scale[i] * seen[j]
                jg[i, 9:12] = 0.0
                jg[i, 9 + i] = -scale[i]
            d_bg = kmat @ (lag @ dm_dbg + tau * _skew(seen))
            d_tau = kmat @ np.cross(d_lag, seen)
            k_lag = kmat @ lag
            d_u = k_lag @ dm_du
            jw = np.empty((3, 2))
            dr_dm = np.empty((3, 3))
            for i in range(3):
                jg[i, 12:15] = -scale[i] * d_bg[i]
                jg[i, 15] = -scale[i] * d_tau[i]
                jw[i] = -scale[i] * d_u[i]
                dr_dm[i] = -scale[i] * k_lag[i]
            h_gg += jg.T @ jg
            g_g += jg.T @ r
            h_gw[w] += jg.T @ jw
            h_ww[w] += jw.T @ jw
            g_w[w] += jw.T @ r
            if with_gyro:
                jt_dm[i_win, :N_GLOBAL] = jg.T @ dr_dm
                jt_dm[i_win, N_GLOBAL:] = jw.T @ dr_dm
        if with_gyro:
            c_gyro += _gyro_noise_term(steps, jt_dm, dm_dw, h_gw[w], h_ww[w], gyro_var,
                                       window_start[w + 1] - window_start[w])
    return residuals, h_gg, g_g, h_gw, h_ww, g_w, c_gyro


@njit(cache=True)
def _gyro_noise_term(steps, jt_dm, dm_dw, h_gw, h_ww, gyro_var, length):
    """One window's share of ``C_gyro`` (see :func:`batch_normal_equations`)."""
    coupling = h_gw @ np.linalg.inv(h_ww + 1e-9 * np.eye(2))
    later = np.zeros((N_GLOBAL + 2, 3))  # sum over later samples of J^T dr/dm d m / d m_i
    previous = np.zeros((N_GLOBAL, 3))  # reduced sensitivity to the next step's rate
    term = np.zeros((N_GLOBAL, N_GLOBAL))
    for i in range(length - 1, -1, -1):
        if i + 1 < length:
            later = later @ steps[i + 1]
        later = later + jt_dm[i]
        current = np.zeros((N_GLOBAL, 3))
        if i > 0:
            full = later @ dm_dw[i]
            current = full[:N_GLOBAL] - coupling @ full[N_GLOBAL:]
        a = 0.5 * (current + previous)
        term += (a * gyro_var) @ a.T
        previous = current
    return term
