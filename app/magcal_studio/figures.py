"""The data behind the paper's Figs. 3-5, ready to draw (Qt-free).

Roll, pitch and yaw of every estimator, wrapped into one 360 deg window per angle centred on
the reference's circular mean (a roll near +-180 deg stays in one piece, a yaw that turns
stays within +-180 deg of where the reference mostly points, never unwrapped to thousands of
degrees); a jump across the window's edge is a gap in the curve, not a vertical line. The
heading error over time is BROAD's, of ``q_est * q_ref^-1``, from :mod:`magcal.validation`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from magcal.geometry import rotation_from_euler_deg, wxyz
from magcal.validation import ValidationReport, error_angles

ANGLES = ("roll", "pitch", "yaw")
WRAPPED = (0, 2)  # roll and yaw wrap; pitch lies in -90..90
REFERENCE = "reference"


@dataclass
class PostureFigures:
    """Time (s from the start), Euler angles (deg) by series name, heading errors (deg)."""

    source: str
    time: np.ndarray
    euler: dict[str, np.ndarray]
    heading_error: dict[str, np.ndarray] = field(default_factory=dict)
    has_reference: bool = False
    centres: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def estimators(self) -> list[str]:
        return [name for name in self.euler if name != REFERENCE]

    def at(self, seconds: float) -> int:
        """The sample nearest to ``seconds``."""
        if not len(self.time):
            return 0
        return int(np.clip(np.searchsorted(self.time, seconds), 0, len(self.time) - 1))

    def rotations(self, index: int) -> dict[str, np.ndarray]:
        """Body -> world rotation matrices of every series at sample ``index`` (NaN skipped)."""
        out = {}
        for name, angles in self.euler.items():
            if np.isfinite(angles[index]).all():
                out[name] = rotation_from_euler_deg(angles[index]).as_matrix()
        return out


def circular_mean_deg(angles: np.ndarray) -> float:
    finite = angles[np.isfinite(angles)]
    if not len(finite):
        return 0.0
    radians = np.radians(finite)
    return float(np.degrees(np.arctan2(np.mean(np.sin(radians)), np.mean(np.cos(radians)))))


def wrap_near(angles: np.ndarray, centre: float) -> np.ndarray:
    """``angles`` (deg) moved by whole turns into ``centre - 180 .. centre + 180``."""
    return (np.asarray(angles) - centre + 180.0) % 360.0 - 180.0 + centre


def gaps_at_wraps(time: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A NaN inserted where the curve jumps by more than half a turn (its window's edge)."""
    jumps = np.flatnonzero(np.abs(np.diff(values)) > 180.0) + 1
    if not len(jumps):
        return time, values
    return (np.insert(time.astype(float), jumps, np.nan),
            np.insert(values.astype(float), jumps, np.nan))


def heading_error_deg(estimate: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Signed heading error (deg) over time of an estimate against the reference (Euler deg,
    heading offset already removed); NaN where either is undefined."""
    out = np.full(len(reference), np.nan)
    valid = np.isfinite(estimate).all(axis=1) & np.isfinite(reference).all(axis=1)
    if valid.any():
        q_est = wxyz(rotation_from_euler_deg(estimate[valid]))
        q_ref = wxyz(rotation_from_euler_deg(reference[valid]))
        out[valid] = np.degrees(error_angles(q_est, q_ref)[0])
    return out


def _follow(wrapped: np.ndarray, estimate: np.ndarray, reference: np.ndarray,
            reference_wrapped: np.ndarray, centres: tuple[float, ...]) -> np.ndarray:
    """The estimate as the (wrapped) reference plus its difference to it within +-180 deg,
    kept in the reference's window: it breaks where the reference does, and on its own only
    where it leaves the window (never drawn up to 400 deg beside a reference near its edge)."""
    out = wrapped.copy()
    for axis in WRAPPED:
        follows = reference_wrapped[:, axis] + wrap_near(estimate[:, axis] - reference[:, axis],
                                                         0.0)
        valid = np.isfinite(follows)
        out[valid, axis] = wrap_near(follows[valid], centres[axis])
    return out


def build(source: str, time: np.ndarray, euler: dict[str, np.ndarray]) -> PostureFigures:
    """Wrapped angles and heading errors for series ``euler`` (the reference, when there is
    one, named :data:`REFERENCE`)."""
    time = np.asarray(time, dtype=float)
    time = time - time[0] if len(time) else time
    reference = euler.get(REFERENCE)
    has_reference = bool(reference is not None and np.isfinite(reference).any())
    wrapped = {}
    for name, angles in euler.items():
        # Without a reference each series has its own heading: each its own window.
        like = reference if has_reference else angles
        angles = np.array(angles, dtype=float)
        for axis in WRAPPED:
            angles[:, axis] = wrap_near(angles[:, axis], circular_mean_deg(like[:, axis]))
        wrapped[name] = angles
    like = reference if has_reference else next(iter(euler.values()), np.zeros((0, 3)))
    centres = tuple(circular_mean_deg(like[:, axis]) if axis in WRAPPED else 0.0
                    for axis in range(3))
    if has_reference:  # estimates drawn within half a turn of the reference, sample by sample
        for name in wrapped:
            if name != REFERENCE:
                wrapped[name] = _follow(wrapped[name], euler[name], reference,
                                        wrapped[REFERENCE], centres)
    figures = PostureFigures(source, time, wrapped, has_reference=has_reference,
                             centres=centres)
    if has_reference:
        figures.heading_error = {name: heading_error_deg(euler[name], reference)
                                 for name in figures.estimators}
    return figures


def from_report(report: ValidationReport) -> PostureFigures:
    """Figs. 3-5 of a validation report: its estimators against its reference."""
    euler = {REFERENCE: report.reference_euler_deg}
    euler.update({row.name: row.euler_deg for row in report.rows})
    return build(report.recording, report.time, euler)
