"""Calibration methods behind one entry point, :func:`calibrate`.

The methods and their names are in :mod:`magcal.calibration.methods` (one table).
:func:`prepare` does what every method of one recording shares (the motion check and the
ellipsoid fit that starts the iterative methods), so that a session runs it once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..recording import Recording
from ..sensors import SensorDescription, load_sensor
from .consistency import gyro_consistency
from .ellipsoid import ellipsoid_calibration
from .excitation import check_conditioning, check_excitation
from .gyro_bias import GyroBias, estimate_gyro_bias, still_samples
from .kondo import KondoSettings, run_kondo
from .methods import METHOD_IDS, METHOD_TABLE, MethodInfo, method_info
from .model import Calibration
from .quality import coverage_numbers, field_numbers, motion_numbers, motion_span
from .refined import RefinedSettings, run_refined
from .verdict import Check, consistency_checks, motion_checks, overall, quality_checks

MIN_SAMPLES = 200
#: Initial 1-sigma of sensitivity and offset, relative to the sensitivity: the ellipsoid
#: fit starts within a few percent; the paper's nominal values can be 2x off.
INIT_SIGMA_REL = {"auto": 0.1, "nominal": 0.5}
METHODS = METHOD_IDS  # command-line ids, in the table's order


@dataclass(frozen=True)
class Preparation:
    """What every method shares for one recording: motion numbers and the motion checks
    (the recording's, shown identically for every method), excitation, the ellipsoid fit (the
    start of the iterative methods) and the gyro's view of it, the gyro bias the paper's
    methods have subtracted (:mod:`.gyro_bias`; their model has none)."""

    motion: dict
    excitation: dict
    ellipsoid: Calibration
    span: tuple[int, int]  # samples the paper's filters use (long rest at the ends left out)
    gyro_bias: GyroBias
    ellipsoid_consistency: dict | None = None
    motion_checks: tuple[Check, ...] = ()


def prepare(recording: Recording) -> Preparation:
    """Check the motion (CalibrationRefused when it cannot calibrate: rest, one axis, one
    plane), fit the ellipsoid, estimate the gyro bias and grade the recording's motion, once."""
    recording.require_samples(MIN_SAMPLES, "calibration")
    still = still_samples(recording)
    excitation = check_excitation(recording, still)
    ellipsoid = ellipsoid_calibration(recording.mag)
    bias = estimate_gyro_bias(recording, ellipsoid, still)
    consistency = gyro_consistency(recording, ellipsoid)
    motion = {**motion_numbers(recording),
              **coverage_numbers(recording, ellipsoid.apply(recording.mag), bias.rad_s)}
    return Preparation(motion, excitation, ellipsoid, motion_span(recording), bias,
                       consistency.to_dict() if consistency else None,
                       tuple(motion_checks(motion)))


def calibrate(recording: Recording, method: str = "2", init: str = "auto",
              sensor: SensorDescription | str | None = None,
              settings: KondoSettings | RefinedSettings | None = None,
              prepared: Preparation | None = None) -> Calibration:
    """Estimate a calibration; raises CalibrationRefused with the cause when it cannot.

    ``prepared`` (from :func:`prepare` on the same recording) skips the shared work."""
    info = method_info(method)
    if init not in INIT_SIGMA_REL:
        raise InputError(f"unknown --init '{init}': use auto or nominal")
    prepared = prepared or prepare(recording)
    if info.id == "refined":
        result = run_refined(recording, settings if isinstance(settings, RefinedSettings)
                             else RefinedSettings(), start=prepared.ellipsoid)
    elif info.id == "ellipsoid":
        result = prepared.ellipsoid.copy()
    else:
        result = _paper_method(recording, int(info.id), init, sensor, settings, prepared)
    check_conditioning(result)
    consistency = (prepared.ellipsoid_consistency if info.id == "ellipsoid" else
                   _consistency_numbers(recording, result))
    result.quality = {**prepared.motion, **field_numbers(recording, result),
                      "excitation": prepared.excitation,
                      "rejected_samples": _rejected_samples(result),
                      "gyro_consistency": consistency}
    if info.id in ("1", "2") and prepared.span != (0, len(recording)):
        result.quality["filtered_span_s"] = [float(recording.time[prepared.span[0]]),
                                             float(recording.time[prepared.span[1] - 1])]
    left_out = result.diagnostics.get("rejected_samples", {})
    if left_out:  # samples a method left out of its estimate (not merely down-weighted)
        result.quality["left_out_samples"] = int(left_out.get("field_norm", 0)
                                                 + left_out.get("residual_outliers", 0))
    judge(result)
    return result


def judge(result: Calibration) -> list[Check]:
    """Grade a calibration by the one set of rules (its quality numbers: the recording's
    motion checks, its own, the gyro's view of it); stores ``verdict`` and ``checks`` in its
    quality numbers (CONTRACTS.md 3) and returns the checks."""
    scale = float(np.mean(np.abs(np.diag(result.soft_iron))))
    info = method_info(result.method)
    checks = (motion_checks(result.quality)
              + quality_checks(result.quality, result.uncertainty, scale)
              + consistency_checks(result.quality.get("gyro_consistency"), info.label,
                                   info.estimates_alignment))
    result.quality["verdict"] = overall(checks)
    result.quality["checks"] = [c.to_dict() for c in checks]
    return checks


def _paper_method(recording, method, init, sensor, settings, prepared) -> Calibration:
    if init == "auto":
        start = prepared.ellipsoid
        sensitivity0, offset0 = np.abs(start.sensitivity), start.offset
    else:
        desc = sensor if isinstance(sensor, SensorDescription) else load_sensor(sensor)
        sensitivity0, offset0 = desc.nominal_sensitivity, desc.nominal_offset
    bias = prepared.gyro_bias
    recording = bias.removed_from(recording)
    if prepared.span != (0, len(recording)):
        recording = recording.slice(*prepared.span)
    result = run_kondo(recording, method, sensitivity0, offset0, init=init,
                       init_sigma_rel=INIT_SIGMA_REL[init], far_start=init == "nominal",
                       settings=settings if isinstance(settings, KondoSettings)
                       else KondoSettings())
    result.gyro_bias_rad_s = bias.rad_s.copy()  # estimated beforehand, beyond the paper
    result.time_offset_s = bias.lag_s
    result.uncertainty.update(gyro_bias_rad_s=bias.sigma_rad_s.tolist(),
                              gyro_bias_deg_s=np.degrees(bias.sigma_rad_s).tolist(),
                              time_offset_s=bias.lag_sigma_s)
    result.diagnostics["gyro_bias"] = {"source": bias.source, "still_s": bias.still_s,
                                       **bias.diagnostics}
    return result


def _consistency_numbers(recording: Recording, result: Calibration) -> dict | None:
    consistency = gyro_consistency(recording, result)
    return consistency.to_dict() if consistency else None


def _rejected_samples(result: Calibration) -> int:
    """Samples left out as disturbed (refined) or gated as innovation outliers (EKF)."""
    rejected = result.diagnostics.get("rejected_samples", {}).get("total")
    return int(rejected if rejected is not None else result.diagnostics.get("gated", 0))


__all__ = ["calibrate", "prepare", "judge", "Check", "Preparation", "Calibration", "KondoSettings",
           "RefinedSettings", "METHODS", "METHOD_IDS", "METHOD_TABLE", "MethodInfo",
           "method_info", "MIN_SAMPLES"]
