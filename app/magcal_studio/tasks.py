"""The work behind the GUI's jobs: plain functions over :mod:`magcal` (Qt-free, run by
:mod:`magcal_studio.workers`). They take ``progress`` and ``cancelled`` callbacks."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from magcal import device  # device.detect: "from magcal.device import detect" names the module
from magcal.calibration import METHOD_IDS, Calibration, calibrate, method_info
from magcal.errors import CalibrationRefused
from magcal.guidance import Guidance, assess
from magcal.recording import Recording, load_recording
from magcal.session import PostureView, Session
from magcal.simulate import SimulationConfig, simulate
from magcal.validation import ValidationReport

REPLAY_HZ = 30.0  # orientation frames kept for the 3D replay


def detect_unit(port: str, progress, cancelled) -> device.Detection:
    """What answers on ``port`` (that port only: :func:`magcal.device.detect` tries the
    handshakes and listens for the streaming protocols there); seconds of waiting, so a job."""
    progress(0, f"asking the unit on {port}")
    return device.detect(port)


def method_label(method: str) -> str:
    return method_info(method).label


@dataclass
class SessionResult:
    """Everything the results page shows for one recording: the core session, and its
    posture view (Figs. 3-5, 3D replay, Table 2) once something calibrated."""

    session: Session
    view: PostureView | None = None

    @property
    def posture_time(self) -> np.ndarray:
        return self.view.time if self.view else np.zeros(0)

    @property
    def posture_euler(self) -> dict[str, np.ndarray]:  # name -> (N, 3) deg
        return self.view.euler_deg if self.view else {}

    @property
    def replay_time(self) -> np.ndarray:
        return self.view.replay_time if self.view else np.zeros(0)

    @property
    def replay_matrices(self) -> np.ndarray:
        return self.view.replay_matrices if self.view else np.zeros((0, 3, 3))

    @property
    def report(self) -> ValidationReport | None:
        return self.view.report if self.view else None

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


def calibrated_result(path: str | Path, progress, cancelled,
                      overrides: dict | None = None) -> SessionResult:
    """Every method on the recording saved at ``path``, then posture when something
    calibrated. Who and what was calibrated comes from the recording's metadata lines (the
    recorder writes the session details there) and ``overrides`` (what the operator assigned),
    never from whatever the widgets show now."""
    progress(2, f"loading {Path(path).name}")
    session = Session.open(path, overrides)
    session.run(METHOD_IDS, progress=lambda p, text: progress(2 + int(0.8 * p), text),
                cancelled=cancelled)
    result = SessionResult(session)
    if session.calibrations:
        cancelled()
        progress(85, "estimating posture (Figs. 3-5, Table 2)")
        result.view = session.posture(REPLAY_HZ)
    progress(100, "done")
    return result


def compute_session(path: str | Path, progress, cancelled) -> SessionResult:
    """:func:`calibrated_result`, refused as a whole when every method was refused."""
    result = calibrated_result(path, progress, cancelled)
    if not result.calibrations:
        raise CalibrationRefused(next(iter(result.refusals.values())),
                                 cause="all-methods-refused")
    return result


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


def start_acquisition(make: Callable[[], device.Acquisition], progress,
                      cancelled) -> device.Acquisition:
    """``make()`` the acquisition and open its port, on a worker thread: a Bluetooth (rfcomm)
    port can take seconds to open. A connection given up meanwhile is stopped here."""
    progress(0, "opening the port")
    acquisition = make()
    try:
        acquisition.start()
        cancelled()
    except BaseException:
        acquisition.stop()
        raise
    return acquisition
