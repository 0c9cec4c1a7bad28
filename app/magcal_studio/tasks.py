"""The work behind the GUI's jobs: plain functions over :mod:`magcal` (Qt-free, run by
:mod:`magcal_studio.workers`). They take ``progress`` and ``cancelled`` callbacks."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from magcal.calibration import METHOD_IDS, Calibration, calibrate, method_info
from magcal.errors import CalibrationRefused
from magcal.guidance import Guidance, assess
from magcal.recording import Recording, load_recording
from magcal.session import Session
from magcal.simulate import SimulationConfig, simulate
from magcal.validation import ValidationReport

REPLAY_HZ = 30.0  # orientation frames kept for the 3D replay


def method_label(method: str) -> str:
    return method_info(method).label


@dataclass
class SessionResult:
    """Everything the results page shows for one recording: the core session, and its
    posture view (Figs. 3-5, 3D replay, Table 2)."""

    session: Session
    posture_time: np.ndarray = field(default_factory=lambda: np.zeros(0))
    posture_euler: dict[str, np.ndarray] = field(default_factory=dict)  # name -> (N, 3) deg
    replay_time: np.ndarray = field(default_factory=lambda: np.zeros(0))
    replay_matrices: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 3)))
    report: ValidationReport | None = None

    @property
    def recording(self) -> Recording:
        return self.session.recording

    @property
    def calibrations(self) -> dict[str, Calibration]:
        return self.session.calibrations

    @property
    def refusals(self) -> dict[str, str]:
        return self.session.refusals


def warm_up(progress, cancelled) -> None:
    """Load the filter kernels (compiled at install; numba compiles them where that could
    not be done) on a short simulated motion, so that the first real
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


def compute_session(path: str | Path, progress, cancelled) -> SessionResult:
    """Every method on the recording saved at ``path``, then posture. Who and what was
    calibrated comes from the recording's metadata lines (the recorder writes the session
    details there), never from whatever the widgets show now."""
    progress(2, f"loading {Path(path).name}")
    session = Session.open(path)
    session.run(METHOD_IDS, progress=lambda p, text: progress(2 + int(0.8 * p), text),
                cancelled=cancelled)
    if not session.calibrations:
        raise CalibrationRefused(next(iter(session.refusals.values())),
                                 cause="all-methods-refused")
    cancelled()
    progress(85, "estimating posture (Figs. 3-5, Table 2)")
    result = SessionResult(session)
    add_posture(result)
    progress(100, "done")
    return result


def add_posture(result: SessionResult) -> None:
    view = result.session.posture(REPLAY_HZ)
    result.posture_time, result.posture_euler = view.time, view.euler_deg
    result.replay_time, result.replay_matrices = view.replay_time, view.replay_matrices
    result.report = view.report


def validate_recording(path: str | Path, session: Session, progress,
                       cancelled) -> ValidationReport:
    """Table 2 of a second (validation) recording with this session's calibrations (the
    recommendation then takes the validation into account)."""
    progress(5, f"loading {Path(path).name}")
    recording = load_recording(path)
    progress(30, "estimating posture")
    return session.validate(recording)


def save_recording(recording: Recording, path: str | Path, progress, cancelled) -> Path:
    return recording.save(path)
