"""Calibration methods behind one entry point, :func:`calibrate`.

=============  ================================================================
``"1"``         paper method 1: EKF on sensitivity and offset (``kondo-1``)
``"2"``         paper method 2: + gyro-to-magnetometer alignment (``kondo-2``)
``"ellipsoid"`` algebraic ellipsoid fit (Li & Griffiths 2004), today's baseline
``"refined"``   beyond the paper: full 3x3 soft iron, gyro bias, time lag, batch ML
=============  ================================================================
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..recording import Recording
from ..sensors import SensorDescription, load_sensor
from .ellipsoid import ellipsoid_calibration
from .excitation import check_conditioning, check_excitation
from .kondo import KondoSettings, run_kondo
from .model import Calibration
from .quality import quality_numbers
from .refined import RefinedSettings, run_refined

METHODS = ("1", "2", "ellipsoid", "refined")
METHOD_NAMES = {"1": "kondo-1", "2": "kondo-2", "ellipsoid": "ellipsoid", "refined": "refined"}
MIN_SAMPLES = 200
#: Initial 1-sigma of sensitivity and offset, relative to the sensitivity: the ellipsoid
#: fit starts within a few percent; the paper's nominal values can be 2x off.
INIT_SIGMA_REL = {"auto": 0.1, "nominal": 0.5}


def calibrate(recording: Recording, method: str = "2", init: str = "auto",
              sensor: SensorDescription | str | None = None,
              settings: KondoSettings | RefinedSettings | None = None) -> Calibration:
    """Estimate a calibration; raises CalibrationRefused with the cause when it cannot."""
    method = str(method)
    if method not in METHODS:
        raise InputError(f"unknown method '{method}': use one of {', '.join(METHODS)}")
    if init not in INIT_SIGMA_REL:
        raise InputError(f"unknown --init '{init}': use auto or nominal")
    recording.require_samples(MIN_SAMPLES, f"calibration with method {method}")
    excitation = check_excitation(recording)
    if method == "refined":
        result = run_refined(recording, settings if isinstance(settings, RefinedSettings)
                             else RefinedSettings())
    elif method == "ellipsoid":
        result = ellipsoid_calibration(recording.mag)
    else:
        result = _paper_method(recording, int(method), init, sensor, settings)
    check_conditioning(result)
    result.quality = quality_numbers(recording, result)
    result.quality["excitation"] = excitation
    result.quality["rejected_samples"] = _rejected_samples(result)
    return result


def _paper_method(recording, method, init, sensor, settings) -> Calibration:
    if init == "auto":
        start = ellipsoid_calibration(recording.mag)
        sensitivity0, offset0 = np.abs(start.sensitivity), start.offset
    else:
        desc = sensor if isinstance(sensor, SensorDescription) else load_sensor(sensor)
        sensitivity0, offset0 = desc.nominal_sensitivity, desc.nominal_offset
    return run_kondo(recording, method, sensitivity0, offset0, init=init,
                     init_sigma_rel=INIT_SIGMA_REL[init], far_start=init == "nominal",
                     settings=settings or KondoSettings())


def _rejected_samples(result: Calibration) -> int:
    """Samples left out as disturbed (refined) or gated as innovation outliers (EKF)."""
    rejected = result.diagnostics.get("rejected_samples", {}).get("total")
    return int(rejected if rejected is not None else result.diagnostics.get("gated", 0))


__all__ = ["calibrate", "Calibration", "KondoSettings", "RefinedSettings", "METHODS",
           "METHOD_NAMES"]
