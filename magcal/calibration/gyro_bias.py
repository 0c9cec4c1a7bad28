"""The gyro bias, estimated before the paper's methods (which model none; beyond the paper).

A MEMS gyro reads its bias (0.5-2 deg/s is ordinary for phone and low-cost units) on top of
the rate. Methods 1 and 2 propagate the field with the raw rate, so a bias turns their
predicted field away from the readings: they wander, diverge or end degrees off. The bias is
estimated here and subtracted from the gyro before they run:

- **Still stretches** (:func:`still_samples`): windows of ``STILL_WINDOW_S`` where the gyro,
  the accelerometer and the magnetometer all vary by no more than their noise. There the gyro
  reads its bias; the mean over them is precise but blind to a slow steady turn.
- **The motion itself** (:func:`motion_bias`): the calibrated field must turn as the
  bias-corrected gyro says, ``dm/dt = -(w - b) x m``, over windows of 0.5 s
  (:mod:`.gyro_field`, the system the gyro consistency solves too). The ellipsoid start
  leaves the field rotated (misalignment), distorted (soft iron) and, from a motion that
  covers part of the sphere only, off centre (10-20 deg off on short swings), and the
  magnetometer may lag: a first-order correction of the field and the lag are estimated with
  ``b`` (16 unknowns), robustly, the field corrected and the gyro by ``b`` between rounds
  until the bias settles.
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

from ..recording import Recording
from .gyro_field import PRIOR_SIGMA, Windows, fit_gyro_field, window_ends
from .kondo import estimate_mag_noise
from .model import Calibration

STILL_WINDOW_S = 0.5
STILL_NOISE_FACTOR = 3.0  # a still window's spread is within this many noise sigmas
MIN_STILL_S = 1.0  # still stretches shorter than this in total are not used
STILL_FLOOR_RAD_S = np.radians(0.02)  # what hand tremor or a creeping turn may add (1 sigma)
#: A window whose mean rate exceeds this is turning, however quiet its signals: a noisy phone
#: magnetometer hides a steady 20 deg/s turn within 3 noise sigmas over 0.5 s, and no lab
#: unit's bias comes near (ordinary MEMS: 0.5-2 deg/s); its bias then comes from the motion.
MAX_STILL_RATE_RAD_S = np.radians(5.0)
#: Windows of 0.5 s, 8 starting within one window's length; variance factor 2 for the
#: overlap: a reading shared by two windows enters both residuals.
WINDOWS = Windows(0.5, overlap=8, variance_factor=2.0)
LAG_SIGNIFICANT = 3.0  # a lag is applied when beyond this many of its sigmas
MAX_ROUNDS = 8
SETTLED_RAD_S = np.radians(0.002)  # a round that moves the bias less than this ends them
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
        turning = np.linalg.norm(recording.gyr[window].mean(axis=0)) > MAX_STILL_RATE_RAD_S
        still[window] = not turning and all(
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
    ends = window_ends(recording, WINDOWS)
    if len(ends[0]) < 3 * WINDOWS.overlap:
        return None, {"windows": len(ends[0])}
    fit = fit_gyro_field(recording, start.apply(recording.mag), WINDOWS, ends, MAX_ROUNDS,
                         (SETTLED_RAD_S, np.inf, np.inf, np.inf))
    info = {"windows": fit.windows, "rounds": fit.rounds,
            "windows_down_weighted": fit.windows_down_weighted,
            "residual_sigma": fit.residual_sigma, "lag_s": fit.lag_s,
            "lag_sigma_s": float(np.sqrt(fit.covariance[15, 15]))}
    return (fit.bias_rad_s, fit.covariance[:3, :3]), info
