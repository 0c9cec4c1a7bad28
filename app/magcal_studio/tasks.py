"""The work behind the GUI's jobs: plain functions over :mod:`magcal` (Qt-free, run by
:mod:`magcal_studio.workers`). They take ``progress`` and ``cancelled`` callbacks."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from magcal.calibration import METHOD_NAMES, METHODS, Calibration, calibrate
from magcal.errors import CalibrationRefused
from magcal.geometry import rotation_from_wxyz
from magcal.guidance import Guidance, assess
from magcal.posture import fuse_vqf, reference_quaternions
from magcal.recording import Recording, load_recording
from magcal.sensors import SensorDescription
from magcal.simulate import SimulationConfig, simulate
from magcal.validation import (ValidationReport, fusion_name, posture_estimates,
                               validation_table)

REPLAY_HZ = 30.0  # orientation frames kept for the 3D replay


def method_label(method: str) -> str:
    return {"1": "method 1", "2": "method 2"}.get(method, METHOD_NAMES.get(method, method))


@dataclass
class SessionResult:
    """Everything the results page shows for one recording."""

    recording: Recording
    calibrations: dict[str, Calibration]           # by method id, in METHODS order
    refusals: dict[str, str]                        # method id -> reason
    posture_time: np.ndarray = field(default_factory=lambda: np.zeros(0))
    posture_euler: dict[str, np.ndarray] = field(default_factory=dict)  # name -> (N, 3) deg
    replay_time: np.ndarray = field(default_factory=lambda: np.zeros(0))
    replay_matrices: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 3)))
    report: ValidationReport | None = None


def warm_up(progress, cancelled) -> None:
    """Compile the EKF (numba) on a short simulated motion, so that the first real
    calibration is fast."""
    recording, _ = simulate(SimulationConfig(duration_s=20.0, rate_hz=50.0), seed=0)
    for method in ("1", "2"):
        calibrate(recording, method=method)


def live_guidance(recording: Recording, segment: str, calibration: Calibration | None,
                  progress, cancelled) -> Guidance:
    return assess(recording, segment, calibration)


def live_method1(recording: Recording, progress, cancelled) -> Calibration | None:
    """Method 1 on the motion so far; None while it cannot calibrate yet."""
    try:
        return calibrate(recording, method="1")
    except CalibrationRefused:
        return None


def compute_session(path: str | Path, sensor: SensorDescription | None, progress,
                    cancelled) -> SessionResult:
    """Every method in :data:`METHODS` on the recording saved at ``path``, then posture."""
    progress(2, f"loading {Path(path).name}")
    recording = load_recording(path)
    calibrations, refusals = {}, {}
    steps = len(METHODS) + 1
    for index, method in enumerate(METHODS):
        cancelled()
        progress(int(100 * index / steps), f"calibrating: {method_label(method)}")
        try:
            calibrations[method] = calibrate(recording, method=method, sensor=sensor)
        except CalibrationRefused as exc:
            refusals[method] = str(exc)
    if not calibrations:
        raise CalibrationRefused(next(iter(refusals.values())), cause="all-methods-refused")
    cancelled()
    progress(int(100 * len(METHODS) / steps), "estimating posture (Figs. 3-5, Table 2)")
    result = SessionResult(recording, calibrations, refusals)
    add_posture(result, cancelled)
    progress(100, "done")
    return result


def add_posture(result: SessionResult, cancelled) -> None:
    """Posture with gyro only, raw fusion and fusion with each calibration; Table 2 when the
    recording has a reference (the reference-free numbers otherwise)."""
    recording = result.recording
    named = {method_label(m): cal for m, cal in result.calibrations.items()}
    result.report = validation_table(recording, named)
    cancelled()
    result.posture_time = recording.time - recording.time[0]
    if result.report.rows:  # heading offsets to the reference removed
        result.posture_euler = {"reference": result.report.reference_euler_deg}
        result.posture_euler.update({row.name: row.euler_deg for row in result.report.rows})
        estimates = None
    else:
        # no reference to score against: the posture filter's own default, rejection on
        estimates = posture_estimates(recording, named, mag_rejection=True)
        result.posture_euler = {name: est.euler_deg for name, est in estimates.items()}
    best = next(m for m in ("2", *METHODS) if m in result.calibrations)
    reference = reference_quaternions(recording)
    if reference is not None and np.isfinite(reference[:, 0]).all():
        quat = reference
    elif estimates:
        quat = estimates[fusion_name(method_label(best))].quat
    else:
        quat = fuse_vqf(recording, result.calibrations[best]).quat
    step = max(1, int(round(recording.rate_hz / REPLAY_HZ)))
    result.replay_time = result.posture_time[::step]
    result.replay_matrices = rotation_from_wxyz(quat[::step]).as_matrix()


def validate_recording(path: str | Path, calibrations: dict[str, Calibration], progress,
                       cancelled) -> ValidationReport:
    """Table 2 of a second (validation) recording with this session's calibrations."""
    progress(5, f"loading {Path(path).name}")
    recording = load_recording(path)
    progress(30, "estimating posture")
    return validation_table(recording, {method_label(m): c for m, c in calibrations.items()})


def save_recording(recording: Recording, path: str | Path, progress, cancelled) -> Path:
    return recording.save(path)
