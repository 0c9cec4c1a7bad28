"""One set of quality rules for every calibration: ``quality.verdict`` and ``quality.checks``
(CONTRACTS.md 3), used alike by the command line and the app.

Each check grades one number against two limits: at or better than ``good`` passes, worse
than ``poor`` fails, in between warns. The overall verdict is the worst check. The limits
follow the tools labs know (MotionCal's gaps and variance, ArduPilot's fitness, PX4's
rotation minimum) and the uncertainty the filter reports (METHOD.md, "physical floor"). The
residual limits leave room for what real units show after a good calibration: the project's
nine real recordings keep 1.4-3.6 % of the field with every method (room and body).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .excitation import FIX_MOTION

VERDICTS = ("pass", "warn", "fail")
#: Share of the 100 sphere regions the calibrated field should visit. A body-worn unit
#: cannot point everywhere (the paper's motion leaves ~60 % of the regions empty).
COVERAGE_GOOD, COVERAGE_POOR = 25.0, 12.5
ROTATION_GOOD_DEG, ROTATION_POOR_DEG = 360.0, 90.0  # about the least-rotated body axis
#: A short motion alone never fails: what it leaves undetermined shows in the uncertainty,
#: coverage and rotation checks.
DURATION_GOOD_S, DURATION_POOR_S = 20.0, 0.0
RESIDUAL_GOOD, RESIDUAL_POOR = 2.0, 5.0              # % of the field
SIGMA_GOOD, SIGMA_POOR = 0.2, 1.0                     # worst 1-sigma, % of the field
ALIGNMENT_SIGMA_GOOD_DEG, ALIGNMENT_SIGMA_POOR_DEG = 0.2, 1.0
LEFT_OUT_GOOD, LEFT_OUT_POOR = 5.0, 25.0              # % of the samples


@dataclass(frozen=True)
class Check:
    name: str
    verdict: str
    value: float | None
    limit: float | None  # the limit the value is judged against (the one it missed, if any)
    message: str

    def to_dict(self) -> dict:
        return asdict(self)


def _grade(name, value, good, poor, higher_is_better, shown, advice) -> Check:
    better = (lambda a, b: a >= b) if higher_is_better else (lambda a, b: a <= b)
    if better(value, good):
        verdict, limit = "pass", good
    elif better(value, poor):
        verdict, limit = "warn", good
    else:
        verdict, limit = "fail", poor
    message = f"{name} {shown}" + ("" if verdict == "pass" else f": {advice}")
    return Check(name, verdict, float(value), float(limit), message)


def quality_checks(quality: dict, uncertainty: dict | None = None,
                   soft_iron_scale: float | None = None) -> list[Check]:
    """Every check that applies to these quality numbers (and 1-sigma, where given)."""
    checks = [_coverage(quality), _rotation(quality), _duration(quality), _residual(quality)]
    if uncertainty and soft_iron_scale:
        checks += _uncertainty(uncertainty, soft_iron_scale)
    if "left_out_samples" in quality:
        share = 100.0 * quality["left_out_samples"] / quality["samples"]
        checks.append(_grade("samples left out", share, LEFT_OUT_GOOD, LEFT_OUT_POOR, False,
                             f"{share:.1f} % of the samples left out as disturbed",
                             "move away from metal, magnets and electronics and record again"))
    return checks


def overall(checks: list[Check]) -> str:
    return max((c.verdict for c in checks), key=VERDICTS.index, default="pass")


def _coverage(q: dict) -> Check:
    covered = 100.0 - q["gaps_percent"]
    return _grade("field directions covered", covered, COVERAGE_GOOD, COVERAGE_POOR, True,
                  f"{covered:.0f} % of the sphere (target {COVERAGE_GOOD:.0f} %)",
                  "point the sensor in more directions: " + FIX_MOTION)


def _rotation(q: dict) -> Check:
    rotation = np.asarray(q["rotation_deg"], dtype=float)
    weakest = int(np.argmin(rotation))
    return _grade("rotation per body axis", rotation[weakest], ROTATION_GOOD_DEG,
                  ROTATION_POOR_DEG, True,
                  " / ".join(f"{r:.0f}" for r in rotation) + " deg about x / y / z",
                  f"little rotation about body {'xyz'[weakest]}: add that motion")


def _duration(q: dict) -> Check:
    return _grade("duration", q["duration_s"], DURATION_GOOD_S, DURATION_POOR_S, True,
                  f"{q['duration_s']:.0f} s", f"short: move for {DURATION_GOOD_S:.0f} s or more")


def _residual(q: dict) -> Check:
    residual = 100.0 * q["residual_rms"]
    return _grade("residual RMS", residual, RESIDUAL_GOOD, RESIDUAL_POOR, False,
                  f"{residual:.2f} % of the field",
                  "the field magnitude is not constant: calibrate away from metal and "
                  "electronics")


def _uncertainty(sigma: dict, scale: float) -> list[Check]:
    checks = []
    relative = [100.0 * np.max(np.asarray(sigma[k], dtype=float)) / scale
                for k in ("offset", "sensitivity") if k in sigma]
    if relative:
        worst = max(relative)
        checks.append(_grade("parameter uncertainty", worst, SIGMA_GOOD, SIGMA_POOR, False,
                             f"worst 1-sigma {worst:.2f} % of the field",
                             "record a longer motion: " + FIX_MOTION))
    if "alignment_rotvec_deg" in sigma:
        worst = float(np.max(sigma["alignment_rotvec_deg"]))
        checks.append(_grade("alignment uncertainty", worst, ALIGNMENT_SIGMA_GOOD_DEG,
                             ALIGNMENT_SIGMA_POOR_DEG, False, f"1-sigma {worst:.2f} deg",
                             "record a longer motion: " + FIX_MOTION))
    return checks
