"""Is the motion rich enough to calibrate, and is the estimate determined? Refuse with the
cause and the motion that would fix it.

Before estimating (:func:`check_excitation`, every method):

- **rotation seen**: at least ``MIN_TOTAL_ROTATION_DEG`` of gyro rotation (PX4 refuses below
  0.5 rad), about at least two independent axes. Rotation is counted outside the still
  stretches, with the gyro's reading there (its bias) subtracted: a gyro at rest reads its
  bias plus noise, 1 deg/s is 60 deg a minute, and a pure-rest recording once passed this
  check and left the methods to diverge or fit an ellipsoid to noise. Rotation about one
  axis only leaves the offset and gain along that axis (and the alignment about it)
  unobservable; an ellipsoid fit then sees only a circle.
- **field-direction coverage**: the raw readings must not lie in one plane (a circle of the
  ellipsoid): the offset and gain across that plane would be unobservable.

After estimating (:func:`check_conditioning`, methods that report uncertainty): the 1-sigma
of the offset, gain and alignment must be small; large values mean the motion did not
determine them (ill-conditioned estimate) even though it passed the checks above.
"""

from __future__ import annotations

import numpy as np

from ..errors import CalibrationRefused
from ..recording import Recording
from .model import Calibration
from .quality import rotation_axis_spread

MIN_TOTAL_ROTATION_DEG = 30.0  # PX4 refuses below 0.5 rad (29 deg) of gyro rotation
MIN_SECOND_AXIS_RATIO = 0.02  # second / first principal rotation "energy"
MIN_FIELD_THICKNESS = 0.05  # thinnest / widest spread of the raw readings (sqrt of eigenvalues)
#: Largest acceptable 1-sigma: offset and gain relative to the field, alignment in degrees.
MAX_RELATIVE_SIGMA = 0.01
MAX_ALIGNMENT_SIGMA_DEG = 1.0
MIN_FIELD_SAMPLES = 50  # rows with a field (a lower-rate magnetometer fills only some)
AXIS_NAMES = ("x", "y", "z")
FIX_MOTION = ("rotate the segment back and forth about all three axes (also tilt it forward "
              "and sideways)")


def excitation_summary(recording: Recording, still: np.ndarray | None = None) -> dict:
    """The numbers the checks judge, for the profile's quality section. ``still``: samples
    at rest (:func:`magcal.calibration.gyro_bias.still_samples`), whose mean gyro is taken
    as its bias and where no rotation is counted."""
    still = np.zeros(len(recording), bool) if still is None else still
    moved = recording.slice(0)
    if still.any():
        moved.gyr = recording.gyr - recording.gyr[still].mean(axis=0)
    dt = np.diff(recording.time)
    spread = rotation_axis_spread(moved)
    field = np.sqrt(np.clip(np.linalg.eigvalsh(np.cov(recording.field_mag.T)), 0.0, None))
    rotation = np.sum(np.linalg.norm(moved.gyr[1:], axis=1) * dt * ~still[1:])
    axes = int(np.sum(spread >= MIN_SECOND_AXIS_RATIO * spread[0])) if spread[0] > 0 else 0
    return {"total_rotation_deg": float(np.degrees(rotation)), "rotation_axes_seen": axes,
            "field_thickness": float(field[0] / field[-1]) if field[-1] > 0 else 0.0}


def check_excitation(recording: Recording, still: np.ndarray | None = None) -> dict:
    """Refuse degenerate motion (CalibrationRefused, exit 3); returns :func:`excitation_summary`."""
    n_field = int(np.count_nonzero(recording.has_field))
    if n_field < MIN_FIELD_SAMPLES:
        raise CalibrationRefused(
            f"only {n_field} magnetometer samples in {recording.duration:.0f} s (at least "
            f"{MIN_FIELD_SAMPLES} are needed): record a longer motion", cause="few-field-samples")
    summary = excitation_summary(recording, still)
    if summary["total_rotation_deg"] < MIN_TOTAL_ROTATION_DEG:
        raise CalibrationRefused(
            f"the segment hardly moved ({summary['total_rotation_deg']:.0f} deg of rotation in "
            f"{recording.duration:.0f} s): perform the calibration motion, rotating the segment "
            "back and forth about all three axes", cause="static")
    if summary["rotation_axes_seen"] < 2:
        axis = _dominant_axis(recording.gyr)
        raise CalibrationRefused(
            f"rotation about one axis only (body {axis}): the {axis} offset and gain are "
            "unobservable; also tilt the segment forward and sideways",
            cause="single-axis-rotation")
    if summary["field_thickness"] < MIN_FIELD_THICKNESS:
        axis = _normal_axis(recording.field_mag)
        raise CalibrationRefused(
            f"the field direction stayed in one plane (the readings hardly change along the "
            f"magnetometer's {axis} axis): the {axis} offset and gain are unobservable; "
            f"{FIX_MOTION}", cause="planar-field")
    return summary


def check_conditioning(calibration: Calibration) -> None:
    """Refuse an estimate whose reported 1-sigma shows it is not determined by the motion."""
    sigma = calibration.uncertainty
    scale = float(np.mean(np.abs(np.diag(calibration.soft_iron))))
    worst = []  # (value, limit, parameter, axis, shown)
    for key in ("offset", "sensitivity"):
        if key in sigma:
            rel = np.asarray(sigma[key]) / scale
            worst.append((rel.max(), MAX_RELATIVE_SIGMA, key, rel.argmax(),
                          f"{100 * rel.max():.1f} % of the field"))
    if "alignment_rotvec_deg" in sigma:
        deg = np.asarray(sigma["alignment_rotvec_deg"])
        worst.append((deg.max(), MAX_ALIGNMENT_SIGMA_DEG, "alignment", deg.argmax(),
                      f"{deg.max():.1f} deg"))
    for value, limit, key, axis, shown in worst:
        if not value <= limit:
            raise CalibrationRefused(
                f"ill-conditioned estimate: the {AXIS_NAMES[axis]} {key} is determined only to "
                f"{shown} (1 sigma); record a longer motion and {FIX_MOTION}",
                cause="ill-conditioned")


def _dominant_axis(gyr: np.ndarray) -> str:
    _, vectors = np.linalg.eigh(gyr.T @ gyr)
    return AXIS_NAMES[int(np.argmax(np.abs(vectors[:, -1])))]


def _normal_axis(mag: np.ndarray) -> str:
    _, vectors = np.linalg.eigh(np.cov(mag.T))
    return AXIS_NAMES[int(np.argmax(np.abs(vectors[:, 0])))]
