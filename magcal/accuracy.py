"""The accuracy metric of the benchmarks: direction error of a calibration against truth.

Apply the calibration to noise-free readings of the true field over uniformly spread
body-frame directions; report the angle between the calibrated and the true field.
"""

from __future__ import annotations

import numpy as np

from .calibration.model import Calibration
from .geometry import angle_between_deg, fibonacci_sphere


def direction_errors_deg(estimate: Calibration, truth: Calibration, n: int = 2000) -> np.ndarray:
    field_body = fibonacci_sphere(n)
    raw = truth.raw_from_body(field_body)
    return angle_between_deg(estimate.apply(raw), field_body)


def direction_error_summary(estimate: Calibration, truth: Calibration) -> dict:
    err = direction_errors_deg(estimate, truth)
    return {"median_deg": float(np.median(err)), "max_deg": float(np.max(err))}
