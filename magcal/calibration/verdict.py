"""One set of quality rules for every calibration: ``quality.verdict`` and ``quality.checks``
(CONTRACTS.md 3), used alike by the command line and the app.

**The promise** (CONTRACTS.md 3, third version): ``pass`` means the calibrated field's
direction is within 1 deg of the true one (median over the sphere of directions, body frame),
``warn`` within 3 deg, ``fail`` worse or not known. The checks keep it:

- **motion checks** (:func:`motion_checks`), a property of the recording computed once and
  shared by every method and the recommendation: field directions covered, rotation per body
  axis, time in motion (not rest);
- **gyro consistency** (:mod:`.consistency`), for any calibration: the calibrated field
  carried forward by the gyro against the measured one gives an estimate of the direction
  error the promise is about, with its sigma: pass when two sigma above it is within 1 deg,
  fail when one sigma above it is beyond 3 deg;
- **model adequacy**: a method whose model has no alignment (method 1, the ellipsoid) against
  the misalignment the recording shows;
- the field-norm residual, the method's own 1-sigma and the samples left out.

Each check grades one number against two limits: at or better than ``good`` passes, worse
than ``poor`` fails, in between warns. The overall verdict is the worst check. Why each limit
is where it is: the README's verdict section (measured by ``benchmarks/bench_verdict.py``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .excitation import FIX_MOTION

VERDICTS = ("pass", "warn", "fail")
#: The promise, in degrees of median direction error.
PASS_DEG, WARN_DEG = 1.0, 3.0
#: The gyro's estimate passes when two sigma above it is within 1 deg (a pass is what users
#: trust unseen), fails when one sigma above it is beyond 3 deg (a fail throws the profile
#: away); its limits are the promise's less that many sigma.
PASS_SIGMAS, FAIL_SIGMAS = 2.0, 1.0
#: Share of the 100 sphere regions the field visited while the segment moved. A body-worn
#: unit cannot point everywhere (the paper's motion leaves ~60 % of the regions empty).
COVERAGE_GOOD, COVERAGE_POOR = 25.0, 12.5
ROTATION_GOOD_DEG, ROTATION_POOR_DEG = 360.0, 90.0  # about the least-rotated body axis
MOVING_GOOD_S, MOVING_POOR_S = 20.0, 5.0             # time in motion (the rest excluded)
RESIDUAL_GOOD, RESIDUAL_POOR = 0.02, 0.05            # fraction of the field
SIGMA_GOOD, SIGMA_POOR = 0.2, 1.0                     # worst 1-sigma, % of the field
ALIGNMENT_SIGMA_GOOD_DEG, ALIGNMENT_SIGMA_POOR_DEG = 0.2, 1.0
LEFT_OUT_GOOD, LEFT_OUT_POOR = 5.0, 25.0              # % of the samples
#: A rotation by t turns the median direction of the sphere by 0.87 t (sin 60 deg): the
#: misalignment that keeps the promise's 1 and 3 deg.
MISALIGNMENT_GOOD_DEG, MISALIGNMENT_POOR_DEG = PASS_DEG / np.sin(np.pi / 3), WARN_DEG / np.sin(
    np.pi / 3)


@dataclass(frozen=True)
class Check:
    name: str
    verdict: str
    value: float | None
    limit: float | None  # the limit the value is judged against (the one it missed, if any)
    message: str
    unit: str = ""
    fail_limit: float | None = None  # worse than this fails

    def to_dict(self) -> dict:
        return asdict(self)


def _grade(name, value, good, poor, higher_is_better, shown, advice, unit) -> Check:
    better = (lambda a, b: a >= b) if higher_is_better else (lambda a, b: a <= b)
    if better(value, good):
        verdict, limit = "pass", good
    elif better(value, poor):
        verdict, limit = "warn", good
    else:
        verdict, limit = "fail", poor
    message = f"{name}: {shown}" + ("" if verdict == "pass" else f"; {advice}")
    return Check(name, verdict, float(value), float(limit), message, unit, float(poor))


def motion_checks(motion: dict) -> list[Check]:
    """The recording's checks (shared by every method): coverage, rotation, time in motion."""
    return [_coverage(motion), _rotation(motion), _moving(motion)]


def quality_checks(quality: dict, uncertainty: dict | None = None,
                   soft_iron_scale: float | None = None) -> list[Check]:
    """The checks of one calibration's own numbers: residual, 1-sigma, samples left out."""
    checks = [_residual(quality)]
    if uncertainty and soft_iron_scale:
        checks += _uncertainty(uncertainty, soft_iron_scale)
    if "left_out_samples" in quality:
        share = 100.0 * quality["left_out_samples"] / quality["samples"]
        checks.append(_grade("samples left out", share, LEFT_OUT_GOOD, LEFT_OUT_POOR, False,
                             f"{share:.1f} % of the samples, their field disturbed",
                             "move away from metal, magnets and electronics and record again",
                             "%"))
    return checks


def consistency_checks(consistency: dict | None, label: str,
                       estimates_alignment: bool) -> list[Check]:
    """The gyro's view of a calibration (``quality.gyro_consistency``, :mod:`.consistency`),
    and what its model lacks."""
    name = "direction error by the gyro"
    if not consistency:
        return [Check(name, "fail", None, WARN_DEG, f"{name}: not known (too few samples to "
                      f"compare the field with the gyro); {FIX_MOTION}", "deg", WARN_DEG)]
    c = consistency
    error, sigma = c["error_deg"], c["error_sigma_deg"]
    if error <= PASS_DEG or sigma > error / 2:  # the motion did not pin the error down
        advice = "not known closely enough: record a longer motion, " + FIX_MOTION
    else:
        advice = ("the calibrated field does not turn as the gyro says: use a method whose "
                  "model fits this unit (refined)")
    checks = [_grade(name, error, PASS_DEG - PASS_SIGMAS * sigma, WARN_DEG - FAIL_SIGMAS * sigma,
                     False, f"{error:.2f} +- {sigma:.2f} deg (median over the sphere)", advice,
                     "deg")]
    if not estimates_alignment:
        checks.append(_grade(
            "model adequacy", c["misalignment_deg"], MISALIGNMENT_GOOD_DEG,
            MISALIGNMENT_POOR_DEG, False, f"the magnetometer is turned "
            f"{c['misalignment_deg']:.2f} +- {c['misalignment_sigma_deg']:.2f} deg against the "
            f"gyro", f"{label}'s model has no alignment and cannot represent that: use method 2 "
            "or refined", "deg"))
    return checks


def overall(checks: list[Check]) -> str:
    return max((c.verdict for c in checks), key=VERDICTS.index, default="pass")


def _coverage(q: dict) -> Check:
    covered = 100.0 - q["gaps_percent"]
    return _grade("field directions covered", covered, COVERAGE_GOOD, COVERAGE_POOR, True,
                  f"{covered:.0f} % of the sphere while moving (target {COVERAGE_GOOD:.0f} %)",
                  "point the sensor in more directions: " + FIX_MOTION, "%")


def _rotation(q: dict) -> Check:
    rotation = np.asarray(q["rotation_deg"], dtype=float)
    weakest = int(np.argmin(rotation))
    return _grade("rotation per body axis", rotation[weakest], ROTATION_GOOD_DEG,
                  ROTATION_POOR_DEG, True,
                  " / ".join(f"{r:.0f}" for r in rotation) + " deg about x / y / z",
                  f"little rotation about body {'xyz'[weakest]}: add that motion", "deg")


def _moving(q: dict) -> Check:
    moving, total = q["moving_s"], q["duration_s"]
    return _grade("time in motion", moving, MOVING_GOOD_S, MOVING_POOR_S, True,
                  f"{moving:.0f} s of {total:.0f} s" + (", the rest still" if total - moving >= 1
                                                       else ""),
                  f"move for {MOVING_GOOD_S:.0f} s or more: " + FIX_MOTION, "s")


def _residual(q: dict) -> Check:
    residual = q["residual_rms"]
    return _grade("residual RMS", residual, RESIDUAL_GOOD, RESIDUAL_POOR, False,
                  f"{100 * residual:.2f} % of the field",
                  "the field magnitude is not constant: calibrate away from metal and "
                  "electronics", "fraction of the field")


def _uncertainty(sigma: dict, scale: float) -> list[Check]:
    checks = []
    relative = [100.0 * np.max(np.asarray(sigma[k], dtype=float)) / scale
                for k in ("offset", "sensitivity") if k in sigma]
    if relative:
        worst = max(relative)
        checks.append(_grade("parameter uncertainty", worst, SIGMA_GOOD, SIGMA_POOR, False,
                             f"worst 1-sigma {worst:.2f} % of the field",
                             "record a longer motion: " + FIX_MOTION, "%"))
    if "alignment_rotvec_deg" in sigma:
        worst = float(np.max(sigma["alignment_rotvec_deg"]))
        checks.append(_grade("alignment uncertainty", worst, ALIGNMENT_SIGMA_GOOD_DEG,
                             ALIGNMENT_SIGMA_POOR_DEG, False, f"1-sigma {worst:.2f} deg",
                             "record a longer motion: " + FIX_MOTION, "deg"))
    return checks
