"""Validation of calibrations through posture: the paper's Table 2 (METHOD.md).

For a recording with a reference orientation, :func:`validation_table` estimates posture with
gyro integration only, with VQF fusion on the raw magnetometer and with VQF fusion on each
calibrated magnetometer, and scores them with BROAD's error metrics (Laidig et al. 2021):

- error quaternion ``q_err = q_est * q_ref^-1``, in the world frame;
- heading error ``2 atan(|z/w|)``, inclination error ``2 acos(sqrt(w^2 + z^2))`` of ``q_err``;
- RMSE over the moving samples that have a reference, after removing the constant heading
  offset between the estimate's world frame and the reference's (magnetic north versus the
  motion-capture room's x axis): the circular mean of the heading error.

Without a reference it reports reference-free consistency numbers instead: the spread of the
calibrated field norm (``std |m| / mean |m|``) and the spread of the dip angle between the
field and gravity during still periods. A good calibration makes both small.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.ndimage import uniform_filter1d
from scipy.spatial.transform import Rotation

from .calibration.model import Calibration
from .calibration.quality import MOVING_RAD_S, SMOOTHING_S
from .geometry import angle_between_deg, euler_deg, rotation_from_wxyz, wxyz
from .posture import PostureEstimate, fuse_vqf, integrate_gyro, reference_quaternions
from .recording import Recording
from .sensors import G0
from .serialise import jsonable
from .simulate import SimulationConfig, simulate

#: Moving (MOVING_RAD_S, SMOOTHING_S: calibration.quality): the scored span runs from the first
#: to the last moving sample (rest before and after the motion is left out).
#: Still: averaged rate below STILL_RAD_S and specific force within STILL_ACC_M_S2 of g, so
#: that the accelerometer measures gravity alone.
STILL_RAD_S = 0.05
STILL_ACC_M_S2 = 0.3

METRICS_NOTE = (
    "Errors as in BROAD: q_err = q_est * q_ref^-1 in the world frame, heading error "
    "2 atan(|z/w|), inclination error 2 acos(sqrt(w^2 + z^2)); RMSE over the {moving} moving "
    "samples with a reference, after removing each estimate's constant heading offset to the "
    "reference's world frame (circular mean of its heading error, column 'offset').")


@dataclass
class ValidationRow:
    """One line of Table 2: an estimator and its errors against the reference."""

    name: str
    settings: dict
    heading_rmse_deg: float
    inclination_rmse_deg: float
    heading_offset_deg: float
    euler_deg: np.ndarray = field(repr=False)  # offset removed, for plots (not serialised)

    def to_dict(self) -> dict:
        return {"name": self.name, "heading_rmse_deg": self.heading_rmse_deg,
                "inclination_rmse_deg": self.inclination_rmse_deg,
                "heading_offset_removed_deg": self.heading_offset_deg, "settings": self.settings}


@dataclass
class ConsistencyRow:
    """Reference-free numbers for one magnetometer input (raw or calibrated)."""

    name: str
    field_norm_spread_pct: float
    dip_mean_deg: float
    dip_spread_deg: float
    still_samples: int

    def to_dict(self) -> dict:
        return {"name": self.name, "field_norm_spread_pct": self.field_norm_spread_pct,
                "dip_mean_deg": self.dip_mean_deg, "dip_spread_deg": self.dip_spread_deg,
                "still_samples": self.still_samples}


@dataclass
class ValidationReport:
    recording: str
    samples: int
    moving_samples: int
    reference: str | None  # "ref_q*", "ref Euler" or None
    rows: list[ValidationRow]
    consistency: list[ConsistencyRow]
    notes: list[str]
    time: np.ndarray = field(repr=False)
    reference_euler_deg: np.ndarray | None = field(default=None, repr=False)

    def row(self, name: str) -> ValidationRow:
        return next(r for r in self.rows if r.name == name)

    def to_dict(self) -> dict:
        return jsonable({
            "format": "magcal-validation", "recording": self.recording, "samples": self.samples,
            "moving_samples": self.moving_samples, "reference": self.reference,
            "heading_offset_removed": bool(self.rows),
            "table2": [r.to_dict() for r in self.rows],
            "consistency": [c.to_dict() for c in self.consistency], "notes": self.notes})

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)

    def to_text(self) -> str:
        lines = [f"Table 2 analogue: {self.recording} ({self.samples} samples, reference "
                 f"{self.reference or 'none'})"]
        if self.rows:
            width = max(len(r.name) for r in self.rows) + 2
            lines.append(f"{'':{width}}{'heading RMSE':>14}{'inclination RMSE':>18}"
                         f"{'offset':>14}")
            lines += [f"{r.name:{width}}{r.heading_rmse_deg:>10.2f} deg"
                      f"{r.inclination_rmse_deg:>14.2f} deg{r.heading_offset_deg:>10.1f} deg"
                      for r in self.rows]
        lines.append("Reference-free consistency (calibrated field; still periods for the dip):")
        width = max(len(c.name) for c in self.consistency) + 2
        lines.append(f"{'':{width}}{'|m| spread':>11}{'dip mean':>12}{'dip spread':>12}")
        lines += [f"{c.name:{width}}{c.field_norm_spread_pct:>9.2f} %{_deg(c.dip_mean_deg, 12)}"
                  f"{_deg(c.dip_spread_deg, 12)}" for c in self.consistency]
        return "\n".join(lines + self.notes)


def _deg(value: float, width: int) -> str:
    """An angle for the text table; "n/a" when undefined (no still samples)."""
    return f"{value:.2f} deg".rjust(width) if np.isfinite(value) else "n/a".rjust(width)


def smoothed_rate(recording: Recording) -> np.ndarray:
    window = max(1, int(round(SMOOTHING_S * recording.rate_hz)))
    return uniform_filter1d(np.linalg.norm(recording.gyr, axis=1), window, mode="nearest")


def moving_mask(recording: Recording) -> np.ndarray:
    """Samples from the first to the last moment of motion."""
    moving = smoothed_rate(recording) > MOVING_RAD_S
    mask = np.zeros(len(recording), dtype=bool)
    if moving.any():
        first, last = np.argmax(moving), len(moving) - np.argmax(moving[::-1])
        mask[first:last] = True
    return mask


def still_mask(recording: Recording) -> np.ndarray:
    window = max(1, int(round(SMOOTHING_S * recording.rate_hz)))
    acc_norm = uniform_filter1d(np.linalg.norm(recording.acc, axis=1), window, mode="nearest")
    return (smoothed_rate(recording) < STILL_RAD_S) & (np.abs(acc_norm - G0) < STILL_ACC_M_S2)


def error_angles(q_est: np.ndarray, q_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signed heading error and inclination error (rad) of ``q_est * q_ref^-1``."""
    q_err = wxyz(rotation_from_wxyz(q_est) * rotation_from_wxyz(q_ref).inv())
    w, z = q_err[:, 0], q_err[:, 3]
    heading = 2 * np.arctan2(z, w)  # w >= 0: |heading| = 2 atan(|z/w|)
    inclination = 2 * np.arccos(np.clip(np.hypot(w, z), 0.0, 1.0))
    return heading, inclination


def heading_offset(q_est: np.ndarray, q_ref: np.ndarray) -> float:
    """Constant heading offset (rad) between the two world frames: circular mean error."""
    heading, _ = error_angles(q_est, q_ref)
    return float(np.arctan2(np.mean(np.sin(heading)), np.mean(np.cos(heading))))


def remove_heading_offset(q_est: np.ndarray, offset_rad: float) -> np.ndarray:
    """Rotate the estimate's world frame by ``-offset`` about z: ``Rz(-offset) * q_est``."""
    return wxyz(Rotation.from_rotvec([0.0, 0.0, -offset_rad]) * rotation_from_wxyz(q_est))


def score(name: str, estimate: PostureEstimate, q_ref: np.ndarray,
          scored: np.ndarray) -> ValidationRow:
    """Table 2 row: RMSEs over the ``scored`` samples after the heading-offset removal."""
    offset = heading_offset(estimate.quat[scored], q_ref[scored])
    aligned = replace(estimate, quat=remove_heading_offset(estimate.quat, offset))
    heading, inclination = error_angles(aligned.quat[scored], q_ref[scored])
    rms = lambda a: float(np.degrees(np.sqrt(np.mean(a ** 2))))  # noqa: E731
    return ValidationRow(name, estimate.settings, rms(heading), rms(inclination),
                         float(np.degrees(offset)), aligned.euler_deg)


def consistency(name: str, field: np.ndarray, recording: Recording,
                still: np.ndarray) -> ConsistencyRow:
    """Over the rows with a field sample (``still_samples`` counts the still ones among them)."""
    has = recording.has_field
    still = still & has
    norm = np.linalg.norm(field[has], axis=1)
    # Dip: angle of the field below the horizontal plane (the accelerometer points up).
    dip = 90.0 - angle_between_deg(field[still], -recording.acc[still])
    nan = float("nan")
    return ConsistencyRow(name, float(100 * np.std(norm) / np.mean(norm)),
                          float(np.mean(dip)) if still.any() else nan,
                          float(np.std(dip)) if still.any() else nan, int(still.sum()))


GYRO_ONLY, RAW_FUSION = "gyro integration only", "fusion, no calibration"


def fusion_name(calibration_name: str) -> str:
    return f"fusion + {calibration_name}"


def posture_estimates(recording: Recording, calibrations: dict[str, Calibration], *,
                      mag_rejection: bool = False, variant: str = "offline"
                      ) -> dict[str, PostureEstimate]:
    """Table 2's rows before scoring: gyro only, raw fusion, fusion with each calibration."""
    fusion = lambda cal: fuse_vqf(recording, cal, mag_rejection=mag_rejection,  # noqa: E731
                                  variant=variant)
    estimates = {GYRO_ONLY: integrate_gyro(recording), RAW_FUSION: fusion(None)}
    estimates.update({fusion_name(name): fusion(cal) for name, cal in calibrations.items()})
    return estimates


def validation_table(recording: Recording, calibrations: dict[str, Calibration] | None = None,
                     *, mag_rejection: bool = False, variant: str = "offline") -> ValidationReport:
    """The paper's Table 2 for ``recording``: gyro only, fusion without calibration, fusion
    with each named calibration; plus the reference-free consistency numbers.

    Magnetic disturbance rejection is off by default here: with it, VQF learns to ignore a
    badly calibrated magnetometer and the table would measure the filter, not the calibration.
    """
    calibrations = calibrations or {}
    still = still_mask(recording)
    checks = [consistency("no calibration (raw)", recording.mag, recording, still)]
    checks += [consistency(name, cal.apply(recording.mag), recording, still)
               for name, cal in calibrations.items()]
    notes = [f"Still samples for the dip: {checks[0].still_samples} (averaged rate < "
             f"{STILL_RAD_S} rad/s, |acc| within {STILL_ACC_M_S2} m/s^2 of g"
             + (", with a field sample" if not recording.has_field.all() else "") + ")."]
    q_ref = reference_quaternions(recording)
    scored = moving_mask(recording) & (np.isfinite(q_ref[:, 0]) if q_ref is not None else False)
    report = ValidationReport(recording.name, len(recording), int(scored.sum()),
                              _reference_kind(recording), [], checks, notes, recording.time)
    if q_ref is None or not scored.any():
        why = ("has no reference orientation" if q_ref is None
               else "has no moving samples with a reference orientation")
        notes.insert(0, f"This recording {why}, so only the reference-free consistency "
                        "numbers are shown (Table 2 needs ref_q* or ref_*_deg columns).")
        return report
    estimates = posture_estimates(recording, calibrations, mag_rejection=mag_rejection,
                                  variant=variant)
    report.rows = [score(name, est, q_ref, scored) for name, est in estimates.items()]
    report.reference_euler_deg = _euler_or_nan(q_ref)
    notes[:0] = [METRICS_NOTE.format(moving=int(scored.sum())), "Settings:"]
    notes[2:2] = [f"  {name}: {est.describe()}" for name, est in estimates.items()]
    return report


def _reference_kind(recording: Recording) -> str | None:
    if recording.ref_quat is not None:
        return "ref_q*"
    return "ref Euler" if recording.ref_euler_deg is not None else None


def _euler_or_nan(q: np.ndarray) -> np.ndarray:
    out = np.full((len(q), 3), np.nan)
    valid = np.isfinite(q[:, 0])
    out[valid] = euler_deg(rotation_from_wxyz(q[valid]))
    return out


def print_table2_demo(calibrations: dict[str, Calibration], config: SimulationConfig | None = None,
                      seed: int = 101, file=None) -> ValidationReport:
    """Print Table 2 on a simulated validation motion of the unit in ``config``.

    The validation recording has the calibration recording's sensor (``config``) but the
    "validation" motion and its own ``seed``; the simulator's true calibration is added as a
    last row, showing how much of the remaining error the calibration causes.
    """
    recording, truth = simulate(replace(config or SimulationConfig(), motion="validation"), seed)
    truth_calibration = Calibration.from_dict(truth.calibration_dict(), method="truth")
    report = validation_table(recording, {**calibrations, "simulator truth": truth_calibration})
    report.recording = f"simulated validation motion (seed {seed})"
    print(report.to_text(), file=file or sys.stdout)
    return report
