"""Is the motion rich enough to calibrate? Refuse early, with the motion that would fix it.

Gyro-aided calibration needs rotation about at least two non-parallel axes: rotation about
one axis only leaves the offset and gain along that axis (and the alignment about it)
unobservable; an ellipsoid fit then sees only a circle.
"""

from __future__ import annotations

import numpy as np

from ..errors import CalibrationRefused
from ..recording import Recording
from .quality import rotation_axis_spread

MIN_TOTAL_ROTATION_DEG = 30.0  # PX4 refuses below 0.5 rad (29 deg) of gyro rotation
MIN_SECOND_AXIS_RATIO = 0.02  # second / first principal rotation "energy"
AXIS_NAMES = ("x", "y", "z")


def check_excitation(recording: Recording, needs_gyro: bool = True) -> None:
    dt = np.diff(recording.time)
    total_deg = np.degrees(np.sum(np.linalg.norm(recording.gyr[1:], axis=1) * dt))
    if total_deg < MIN_TOTAL_ROTATION_DEG:
        raise CalibrationRefused(
            f"the segment hardly moved ({total_deg:.0f} deg of rotation in "
            f"{recording.duration:.0f} s): perform the calibration motion, rotating the segment "
            "back and forth about all three axes", cause="static")
    spread = rotation_axis_spread(recording)
    if spread[1] < MIN_SECOND_AXIS_RATIO * spread[0]:
        axis = _dominant_axis(recording)
        raise CalibrationRefused(
            f"rotation about one axis only (body {axis}): the {axis} offset and gain are "
            "unobservable; also tilt the segment forward and sideways",
            cause="single-axis-rotation")


def _dominant_axis(recording: Recording) -> str:
    w = recording.gyr
    _, vectors = np.linalg.eigh(w.T @ w)
    return AXIS_NAMES[int(np.argmax(np.abs(vectors[:, -1])))]
