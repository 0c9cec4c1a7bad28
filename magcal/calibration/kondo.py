"""The paper's methods (Kondo, Doki, Hirose): gyro-aided EKF magnetometer calibration.

- Method 1 (paper eq. 9-10): 9 states ``[m, G, B]``, ``M = G m + B``, ``|m| = 1``.
- Method 2 (paper eq. 11-14): 12 states, plus the gyro-to-magnetometer alignment. Estimated
  as a multiplicative rotation error (singularity-free); the paper's Z-Y-Z angles are
  reported from the result.

The filter runs several passes over the recording: each pass starts from the previous
estimates with their covariance inflated, until the parameters stop moving. The final
pass's covariance gives the 1-sigma uncertainties.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..errors import CalibrationRefused
from ..geometry import zyz_sigma_deg
from ..recording import Recording
from . import _ekf_kernel as kernel
from .excitation import MAX_ALIGNMENT_SIGMA_DEG, MAX_RELATIVE_SIGMA
from .gating import chi2_quantile
from .model import Calibration

DIVERGENCE = {
    kernel.NOT_FINITE: ("non-finite-state", "the state became non-finite"),
    kernel.NOT_POSITIVE_DEFINITE: ("covariance-not-positive-definite",
                                   "the covariance lost positive definiteness"),
    kernel.EXPLODING_INNOVATIONS: ("exploding-innovations",
                                   "the innovations exploded (readings far from the model)"),
    kernel.NONPHYSICAL_GAIN: ("nonphysical-sensitivity", "a sensitivity became zero or negative"),
}
DIVERGENCE_CAUSES = frozenset(cause for cause, _ in DIVERGENCE.values())
HISTORY_POINTS = 400  # per pass: enough for the GUI's convergence plot
LONG_MOTION_S = 45.0  # a motion this long is not asked to be longer
#: Parameter names in messages: sensitivity, offset, alignment rotation vector (deg).
PARAMETER_NAMES = ("Gx", "Gy", "Gz", "Bx", "By", "Bz", "alignment x", "alignment y",
                   "alignment z")


@dataclass(frozen=True)
class KondoSettings:
    """Noise and iteration settings (the paper gives none; these are documented defaults).

    ``gyro_noise`` (rad/s, 1 sigma) drives the process noise of the field direction,
    ``q = gyro_noise^2 dt^2`` per axis. ``mag_noise`` (raw units, 1 sigma) is estimated when
    ``None``: the first pass takes the recording's second differences, but no less than
    ``min_mag_noise_rel`` of the field; every later pass the previous pass's innovation RMS
    (covariance matching), so model errors a method cannot represent (misalignment for
    method 1, lag, interpolated phone data) widen the uncertainties instead of hiding.
    ``norm_noise`` is the 1-sigma of the ``|m|^2 = 1`` pseudo-measurement (room fields vary
    by ~1 % along a segment's path).
    """

    gyro_noise: float = 0.02
    mag_noise: float | None = None
    min_mag_noise_rel: float = 0.02  # first pass only: gentle while far from the answer
    norm_noise: float = 0.01
    #: ``m <- exp(-Ts [w x]) m``. The paper's first-order step ``m - Ts [w x] m`` (False)
    #: under-rotates by ~(w Ts)^3 / 3 per sample: at the 400 deg/s of a brisk segment motion
    #: that doubles the innovation statistics and the parameter error.
    exact_propagation: bool = True
    #: Apply the mean of an interval's two gyro samples (False: the paper's end sample, which
    #: lags the gyro by half a sample; see :func:`_interval_rates`).
    midpoint_rate: bool = True
    max_passes: int = 8
    min_passes: int = 2
    #: Stop when, between two passes, every parameter moved by no more than
    #: ``converged_sigma`` of its own 1-sigma (a change within the estimate's uncertainty), or
    #: all by less than ``converged_relative`` of the field (sensitivity and offset relative to
    #: the mean sensitivity; alignment in rad). The second criterion ends long recordings whose
    #: model errors (soft iron, lag) keep the estimates wandering by a few tiny sigmas.
    converged_sigma: float = 1.0
    converged_relative: float = 5e-4
    #: When ``max_passes`` run out unsettled, the last ``settle_window`` passes show how far
    #: the estimates still wander: within the limits of a determined estimate that wander is
    #: added to their uncertainty; beyond them the calibration is refused (naming the worst).
    settle_window: int = 3
    pass_inflation: float = 100.0  # covariance inflation of the parameters between passes
    #: From pass 2 on, samples whose innovation exceeds this chi-square (4 dof) quantile are
    #: down-weighted (their noise inflated by NIS / gate) and counted as ``gated``.
    gate_probability: float = 1 - 1e-5
    init_alignment_sigma_deg: float = 5.0
    #: Measurement-noise inflation per pass when starting far away (``--init nominal``): gentle
    #: first passes keep the linearisation valid while the estimates travel (annealing).
    far_start_annealing: tuple[float, ...] = (300.0, 100.0, 30.0, 10.0, 3.0, 1.0)


def estimate_mag_noise(mag: np.ndarray) -> np.ndarray:
    """Per-axis 1-sigma noise from second differences (robust to the slow motion signal); rows
    without a field sample (NaN) are left out."""
    mag = mag[np.isfinite(mag).all(axis=1)]
    second = np.diff(mag, n=2, axis=0)
    mad = np.median(np.abs(second - np.median(second, axis=0)), axis=0)
    noise = 1.4826 * mad / np.sqrt(6.0)
    quantum = 1.0 / np.sqrt(12.0)  # at least integer quantisation, for raw counts
    return np.maximum(noise, min(quantum, 1e-3 * np.abs(mag).max()))


def run_kondo(recording: Recording, method: int, sensitivity0: np.ndarray,
              offset0: np.ndarray, *, init: str, init_sigma_rel: float,
              far_start: bool = False, settings: KondoSettings = KondoSettings()
              ) -> Calibration:
    """Estimate with method 1 or 2 from initial sensitivity and offset.

    A start close to the answer runs at the estimated noise from the first pass. Should that
    diverge (a long still stretch lets the filter grow overconfident before the motion
    starts), it is run once more with the far start's gentle annealing passes.

    A lower-rate magnetometer's rows without a field are propagated through (the filter
    starts at the first field sample)."""
    recording = recording.slice(int(np.argmax(recording.has_field)))
    try:
        return _estimate(recording, method, sensitivity0, offset0, init, init_sigma_rel,
                         far_start, settings)
    except CalibrationRefused as refused:
        if far_start or refused.cause not in DIVERGENCE_CAUSES:
            raise
        result = _estimate(recording, method, sensitivity0, offset0, init, init_sigma_rel,
                           True, settings)
        result.diagnostics["annealed_after"] = str(refused)
        return result


def _estimate(recording, method, sensitivity0, offset0, init, init_sigma_rel, far_start,
              settings) -> Calibration:
    n_align = 3 if method == 2 else 0
    gyr, mag = _interval_rates(recording.gyr, settings), np.ascontiguousarray(recording.mag)
    dt = np.concatenate([[0.0], np.diff(recording.time)])
    stride = max(1, len(recording) // HISTORY_POINTS)
    noise_floor = estimate_mag_noise(mag)
    mag_noise = (np.full(3, settings.mag_noise) if settings.mag_noise else
                 np.maximum(noise_floor, settings.min_mag_noise_rel * np.mean(sensitivity0)))
    params = np.concatenate([sensitivity0, offset0])  # G, B; the alignment is kept apart
    alignment = np.eye(3)
    p_params = np.diag(_initial_sigma(sensitivity0, init_sigma_rel, n_align, settings) ** 2)
    annealing = settings.far_start_annealing if far_start else (1.0,)
    gain_floor = 0.05 * np.asarray(sensitivity0, dtype=float)
    gate, passes, history = np.inf, [], []
    snapshots = [_snapshot(params, alignment, np.diag(p_params), n_align)]  # pass 0: the start
    for n_pass, inflation in enumerate(_pass_schedule(annealing, settings.max_passes), 1):
        x0, p0 = _start(mag[0], params, p_params, n_align, wide=far_start and n_pass == 1)
        out = kernel.ekf_pass(gyr, mag, dt, x0, p0, alignment, settings.gyro_noise ** 2,
                              (inflation * mag_noise) ** 2, settings.norm_noise ** 2, gate,
                              settings.exact_propagation, stride,
                              gain_floor if inflation > 1.0 else np.zeros(3))
        x, p, alignment, hist, sigma_hist, nis_sum, n_gated, residual_sq, status, at = out
        if status != kernel.OK:
            raise _divergence(method, n_pass, recording.time[at], status, init)
        params = x[3:9].copy()
        snapshots.append(_snapshot(params, alignment, np.diag(p)[3:], n_align))
        moved, settled = _movement(snapshots[-2], snapshots[-1], x[3:6], settings)
        history.append({"hist": hist, "sigma": sigma_hist})
        n_field = int(np.count_nonzero(recording.has_field))
        passes.append({"pass": n_pass, "nis_mean": nis_sum / n_field, "gated": int(n_gated),
                       "innovation_rms": np.sqrt(residual_sq / n_field).tolist(),
                       "mag_noise": mag_noise.tolist(), "max_change_sigma": moved,
                       "noise_inflation": inflation})
        p_params = p[3:, 3:] * settings.pass_inflation
        if not settings.mag_noise:  # covariance matching for the next pass
            mag_noise = np.maximum(noise_floor, passes[-1]["innovation_rms"])
        if inflation == 1.0:
            gate = chi2_quantile(settings.gate_probability, 4)
            if n_pass - len(annealing) + 1 >= settings.min_passes and settled:
                break
    else:
        p = _unsettled_covariance(recording, method, init, snapshots, p, n_align, settings)
    result = _result(recording, method, x, p, alignment, history, passes, settings, init,
                     sensitivity0, offset0)
    result.diagnostics["converged"] = bool(settled)
    return result


def _interval_rates(gyr: np.ndarray, settings: KondoSettings) -> np.ndarray:
    """The rate applied over each sample interval ``(t[k-1], t[k]]``.

    The paper's eq. 8 applies ``w(t)``, the sample at the interval's end: for a gyro that
    samples the rate (rather than averaging it over the interval) that lags the gyro by half
    a sample, a time offset this method cannot model, and it dominated method 2's error
    (at 100 Hz: 0.07 deg median direction error with it, 0.01 without; at 50 Hz 0.11 vs
    0.03). The mean of the interval's two ends is second-order accurate."""
    rates = np.array(gyr, dtype=float)
    if settings.midpoint_rate:
        rates[1:] = 0.5 * (rates[1:] + rates[:-1])
    return np.ascontiguousarray(rates)


def _pass_schedule(annealing: tuple[float, ...], max_passes: int):
    """Measurement-noise inflation per pass: the annealing passes, then up to ``max_passes``
    at the true noise."""
    yield from annealing[:-1]
    yield from [1.0] * max_passes


def _initial_sigma(sensitivity0, init_sigma_rel, n_align, settings) -> np.ndarray:
    return np.concatenate([init_sigma_rel * np.asarray(sensitivity0),
                           np.full(3, init_sigma_rel * np.mean(sensitivity0)),
                           np.full(n_align, np.radians(settings.init_alignment_sigma_deg))])


def _start(first_reading, params, p_params, n_align, wide: bool):
    """State and covariance at the first sample: the field from the current parameters."""
    m0 = (first_reading - params[3:6]) / params[:3]
    x0 = np.concatenate([m0 / np.linalg.norm(m0), params, np.zeros(n_align)])
    p0 = np.zeros((len(x0), len(x0)))
    p0[:3, :3] = np.eye(3) * (0.5 if wide else 0.1) ** 2
    p0[3:, 3:] = p_params
    return x0, p0


def _snapshot(params, alignment, variances, n_align) -> tuple[np.ndarray, np.ndarray]:
    """One pass's estimates and 1-sigma in reporting units: ``G, B`` (raw units) and, for
    method 2, the alignment's rotation vector (deg)."""
    values = np.concatenate([params, np.degrees(kernel.log_so3(alignment))[:n_align]])
    sigma = np.sqrt(np.asarray(variances, dtype=float)[:6 + n_align])
    sigma[6:] = np.degrees(sigma[6:])
    return values, sigma


def _relative(change: np.ndarray, sensitivity: np.ndarray) -> np.ndarray:
    """Changes as fractions of the field (G and B over the mean sensitivity; alignment in
    rad), i.e. about the field-direction change (rad) each one causes."""
    scale = np.full(len(change), float(np.mean(sensitivity)))
    scale[6:] = 180.0 / np.pi
    return change / scale


def _movement(before, after, sensitivity, settings) -> tuple[float, bool]:
    """How far the parameters moved in a pass (in sigma), and whether that is settled: every
    change within ``converged_sigma`` of its own 1-sigma, or all below ``converged_relative``
    of the field."""
    change = np.abs(after[0] - before[0])
    in_sigma = change / after[1]
    return float(np.max(in_sigma)), bool(
        np.all(in_sigma <= settings.converged_sigma)
        or _relative(change, sensitivity).max() < settings.converged_relative)


def _unsettled_covariance(recording, method, init, snapshots, p, n_align, settings):
    """The pass budget ran out before the estimates settled. Their wandering over the last
    passes is part of their uncertainty: add it to the covariance when it stays within the
    limits a determined estimate must meet (:mod:`.excitation`), refuse otherwise."""
    values = np.array([v for v, _ in snapshots[-settings.settle_window:]])
    wander = _wander(values)
    limits = np.full(len(wander), MAX_RELATIVE_SIGMA)
    limits[6:] = np.radians(MAX_ALIGNMENT_SIGMA_DEG)
    excess = _relative(wander, snapshots[-1][0][:3]) / limits
    if np.all(excess <= 1.0):
        p = p.copy()
        added = wander ** 2
        added[6:] = np.radians(wander[6:]) ** 2
        p[3:9 + n_align, 3:9 + n_align] += np.diag(added)
        return p
    raise _no_convergence(recording, method, init, snapshots, int(np.argmax(excess)),
                          wander, settings)


def _wander(values: np.ndarray) -> np.ndarray:
    """How far each parameter may still be from where the passes head: the spread of the
    last passes, or, when the last two changes go the same way (a geometric approach, ratio
    at most 0.9), the remaining travel when larger. An alternating parameter's limit lies
    within the spread."""
    spread = values.max(axis=0) - values.min(axis=0)
    if len(values) < 3:
        return spread
    last, before = values[-1] - values[-2], values[-2] - values[-3]
    same_way = last * before > 0
    ratio = np.clip(np.divide(last, before, out=np.zeros_like(last), where=same_way), 0, 0.9)
    return np.maximum(spread, np.abs(last) * ratio / (1.0 - ratio))


def _no_convergence(recording, method, init, snapshots, worst, wander, settings):
    name, unit = PARAMETER_NAMES[worst], " deg" if worst >= 6 else ""
    shown = snapshots[-settings.settle_window:]
    first, n_passes = len(snapshots) - len(shown), len(snapshots) - 1
    trail = ", ".join(f"{v[worst]:.4g}" for v, _ in shown)
    return CalibrationRefused(
        f"method {method} did not settle in {n_passes} pass{'es' * (n_passes > 1)} from the "
        f"{init} initial values: {name} went {trail}{unit} over passes {first}-{n_passes}"
        f"{' (0: the initial values)' * (first == 0)}, so it may still move by "
        f"{wander[worst]:.3g}{unit} (1-sigma {shown[-1][1][worst]:.2g}{unit}): "
        + ", ".join(_remedies(recording, init, settings)), cause="no-convergence")


def _remedies(recording, init, settings) -> list[str]:
    """What would let the passes settle, leaving out what this run already did."""
    remedies = ["start from the ellipsoid fit (--init auto)"] if init != "auto" else []
    if settings.max_passes < KondoSettings.max_passes:
        more = f"allow more than {settings.max_passes} passes (default {KondoSettings.max_passes})"
        return remedies + [more]
    remedies.append("record a longer motion about all three axes"
                    if recording.duration < LONG_MOTION_S else
                    "rotate about each axis in turn, then about all three together")
    return remedies + ["or use --method refined (it also models soft iron, gyro bias and lag)"]


def _divergence(method, n_pass, time_s, status, init) -> CalibrationRefused:
    cause, what = DIVERGENCE[status]
    return CalibrationRefused(
        f"method {method} diverged in pass {n_pass} at t = {time_s:.2f} s: {what}. Check that "
        "the recording is a calibration motion of this unit"
        + (" (--init auto starts closer)" if init != "auto" else ""), cause=cause)


def _result(recording, method, x, p, alignment, history, passes, settings, init,
            sensitivity0, offset0) -> Calibration:
    sigma = np.sqrt(np.diag(p))
    uncertainty = {"sensitivity": sigma[3:6].tolist(), "offset": sigma[6:9].tolist()}
    if method == 2:
        uncertainty["alignment_rotvec_deg"] = np.degrees(sigma[9:12]).tolist()
        uncertainty["alignment_zyz_deg"] = zyz_sigma_deg(alignment, p[9:12, 9:12]).tolist()
    last = passes[-1]
    return Calibration(
        method=f"kondo-{method}", offset=x[6:9], soft_iron=np.diag(x[3:6]), alignment=alignment,
        uncertainty=uncertainty, history=_history(recording, history, method),
        diagnostics={"passes": passes, "mag_noise": last["mag_noise"], "init": init,
                     "init_sensitivity": list(map(float, sensitivity0)),
                     "init_offset": list(map(float, offset0)), "settings": asdict(settings),
                     "innovation_rms": last["innovation_rms"], "nis_mean": last["nis_mean"],
                     "gated": last["gated"]})


def _history(recording: Recording, history: list[dict], method: int) -> dict:
    """Convergence of every parameter over all passes, on a pass-continued time axis."""
    t = recording.time - recording.time[0]
    stride = max(1, len(recording) // HISTORY_POINTS)
    pass_length = t[-1] + stride * recording.sample_period
    times = np.concatenate([t[::stride][:len(h["hist"])] + i * pass_length
                            for i, h in enumerate(history)])
    hist = np.vstack([h["hist"] for h in history])
    sig = np.vstack([h["sigma"] for h in history])
    out = {"time_s": times, "pass": np.concatenate([np.full(len(h["hist"]), i + 1)
                                                   for i, h in enumerate(history)]),
           "sensitivity": hist[:, 0:3], "sensitivity_sigma": sig[:, 0:3],
           "offset": hist[:, 3:6], "offset_sigma": sig[:, 3:6]}
    if method == 2:
        out["alignment_rotvec_deg"] = np.degrees(hist[:, 6:9])
        out["alignment_rotvec_sigma_deg"] = np.degrees(sig[:, 6:9])
    return out
