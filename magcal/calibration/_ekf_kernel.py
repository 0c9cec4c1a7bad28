"""One pass of the paper's EKF over a recording, compiled with numba.

State ``x = [m (3), G (3), B (3), delta (3, method 2 only)]``: the unit field in the
magnetometer frame, per-axis sensitivity, offset and -- method 2 -- a small rotation error of
the alignment. Measurement ``y = [M, 1]``, ``h(x) = [G * m + B, |m|^2]`` (paper eq. 10 read
diagonally: the printed ``Gx mx + Gx my + Gx mz`` contradicts the paper's own eq. 1-2 and would
leave ``m`` unobservable).

The alignment is estimated multiplicatively: ``A = A_nom Exp(delta)``, ``delta`` is folded
into ``A_nom`` after every update and reset to zero. This replaces the paper's Z-Y-Z angles,
which are singular at ``theta = 0`` -- exactly where a small misalignment lies.

A Python loop over samples costs ~50 us per step in numpy calls; compiled, a step is ~3 us.
"""

from __future__ import annotations

import numpy as np

from .._jit import njit

#: Status codes returned by the kernel (see ``magcal.calibration.kondo.DIVERGENCE``).
OK, NOT_FINITE, NOT_POSITIVE_DEFINITE, EXPLODING_INNOVATIONS, NONPHYSICAL_GAIN = range(5)
NIS_WINDOW = 200
NIS_EXPLODED = 1e4  # mean NIS over a window; consistent filters give ~4


@njit(cache=True)
def _skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


@njit(cache=True, aot="f8[:, ::1](f8[::1])")
def exp_so3(r):
    """Rotation matrix of rotation vector ``r`` (Rodrigues)."""
    angle = np.sqrt(r[0] ** 2 + r[1] ** 2 + r[2] ** 2)
    k = _skew(r)
    if angle < 1e-9:
        return np.eye(3) + k
    return (np.eye(3) + np.sin(angle) / angle * k
            + (1.0 - np.cos(angle)) / angle ** 2 * (k @ k))


@njit(cache=True, aot="f8[::1](f8[:, ::1])")
def log_so3(rot):
    """Rotation vector of a rotation matrix (angles well below pi)."""
    c = min(1.0, max(-1.0, (np.trace(rot) - 1.0) / 2.0))
    angle = np.arccos(c)
    v = np.array([rot[2, 1] - rot[1, 2], rot[0, 2] - rot[2, 0], rot[1, 0] - rot[0, 1]])
    if angle < 1e-9:
        return v / 2.0
    return v * angle / (2.0 * np.sin(angle))


# nogil: a GUI worker thread leaves the event loop free
@njit(cache=True, nogil=True, aot=(
    "Tuple((f8[::1], f8[:, ::1], f8[:, ::1], f8[:, ::1], f8[:, ::1], f8, i8, f8[::1], i8, i8))"
    "(f8[:, ::1], f8[:, ::1], f8[::1], f8[::1], f8[:, ::1], f8[:, ::1], f8, f8[::1], f8, f8,"
    " b1, i8, f8[::1])"))
def ekf_pass(gyr, mag, dt, x0, p0, alignment0, q_field, r_mag, r_norm, gate_nis,
             exact_propagation, history_stride, gain_floor):
    """Run the filter once over all samples: propagate on every gyro interval, update on
    the rows whose ``mag`` is finite (NaN: no field sample on that row).

    ``gain_floor`` (per axis, 0 to disable) projects the sensitivities back to positive values:
    ``(G, m)`` and ``(-G, -m)`` explain the readings equally well, and a filter started far
    away (the paper's nominal values) otherwise slides into that mirror solution.

    Returns ``(x, P, alignment, history, sigma_history, nis_sum, n_gated, residual_sq,
    status, status_index)`` (``nis_sum`` and ``residual_sq`` summed over the rows with a
    field); history rows hold the parameter estimates (``G, B`` and, for
    method 2, the alignment's rotation vector) every ``history_stride`` samples.
    """
    n_state = x0.shape[0]
    with_alignment = n_state == 12
    n = gyr.shape[0]
    x = x0.copy()
    p = p0.copy()
    alignment = alignment0.copy()
    n_hist = (n + history_stride - 1) // history_stride
    history = np.zeros((n_hist, n_state - 3))
    sigma_history = np.zeros((n_hist, n_state - 3))
    r = np.zeros((4, 4))
    for i in range(3):
        r[i, i] = r_mag[i]
    r[3, 3] = r_norm
    nis_sum, window_nis, n_gated, n_updates = 0.0, 0.0, 0, 0
    residual_sq = np.zeros(3)
    eye = np.eye(n_state)
    for k in range(n):
        # --- predict: the field rotates opposite to the sensor (paper eq. 8 / 11)
        if k > 0:
            w = alignment.T @ gyr[k]  # gyro rate in the magnetometer frame
            m = x[:3].copy()
            f = eye.copy()
            if exact_propagation:
                step = exp_so3(-dt[k] * w)
                x[:3] = step @ m
                f[:3, :3] = step
            else:
                x[:3] = m - dt[k] * np.cross(w, m)
                f[:3, :3] = np.eye(3) - dt[k] * _skew(w)
            if with_alignment:
                f[:3, 9:12] = dt[k] * (_skew(m) @ _skew(w))
            p = f @ p @ f.T
            for i in range(3):
                p[i, i] += q_field * dt[k] ** 2
        # --- update with [M, |m|^2 = 1] where the row has a field sample (a lower-rate
        # magnetometer leaves the others NaN: they are propagated through)
        if np.isfinite(mag[k, 0]):
            m, g, b = x[:3], x[3:6], x[6:9]
            h = np.zeros((4, n_state))
            innovation = np.empty(4)
            for i in range(3):
                h[i, i] = g[i]
                h[i, 3 + i] = m[i]
                h[i, 6 + i] = 1.0
                h[3, i] = 2.0 * m[i]
                innovation[i] = mag[k, i] - (g[i] * m[i] + b[i])
                residual_sq[i] += innovation[i] ** 2
            innovation[3] = 1.0 - (m[0] ** 2 + m[1] ** 2 + m[2] ** 2)
            pht = p @ h.T
            s = h @ pht + r
            s_inv = np.linalg.inv(s)
            nis = innovation @ s_inv @ innovation
            nis_sum += nis
            window_nis += nis
            n_updates += 1
            if n_updates % NIS_WINDOW == 0:
                if window_nis / NIS_WINDOW > NIS_EXPLODED:
                    return (x, p, alignment, history, sigma_history, nis_sum, n_gated,
                            residual_sq, EXPLODING_INNOVATIONS, k)
                window_nis = 0.0
            r_used = r
            if nis > gate_nis:
                # An outlier (local disturbance): down-weight it rather than skip it, so
                # that the field state keeps being corrected and one bad stretch cannot
                # cascade.
                n_gated += 1
                r_used = r * (nis / gate_nis)
                s_inv = np.linalg.inv(h @ pht + r_used)
            gain = pht @ s_inv
            x += gain @ innovation
            joseph = eye - gain @ h
            p = joseph @ p @ joseph.T + gain @ r_used @ gain.T
            if with_alignment:
                alignment = alignment @ exp_so3(x[9:12])
                x[9:12] = 0.0
            p = 0.5 * (p + p.T)
            # --- divergence checks
            for i in range(n_state):
                if not np.isfinite(x[i]):
                    return (x, p, alignment, history, sigma_history, nis_sum, n_gated,
                            residual_sq, NOT_FINITE, k)
                if not p[i, i] > 0.0:
                    return (x, p, alignment, history, sigma_history, nis_sum, n_gated,
                            residual_sq, NOT_POSITIVE_DEFINITE, k)
            for i in range(3):
                if x[3 + i] < gain_floor[i]:  # far start: project onto positive gains
                    x[3 + i] = gain_floor[i]
                if not x[3 + i] > 0.0:
                    return (x, p, alignment, history, sigma_history, nis_sum, n_gated,
                            residual_sq, NONPHYSICAL_GAIN, k)
        if k % history_stride == 0:
            row = k // history_stride
            history[row, :6] = x[3:9]
            if with_alignment:
                history[row, 6:9] = log_so3(alignment)
            for i in range(n_state - 3):
                sigma_history[row, i] = np.sqrt(p[3 + i, 3 + i])
    return x, p, alignment, history, sigma_history, nis_sum, n_gated, residual_sq, OK, n
