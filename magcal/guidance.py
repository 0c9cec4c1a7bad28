"""Live guidance for the calibration motion (Qt-free).

The desktop application asks two questions while the athlete moves: *is the segment still?*
(the "hold still" step) and *is the motion rich enough yet, and if not, what is missing?*
Both are answered here from the recording so far, so that they can be tested without a GUI.

Mounting convention behind the motion phrases: the unit's z axis lies along the segment and
points towards the proximal joint (for the head, trunk and pelvis: up), x points forward.
Rotation about x then tilts the segment sideways, about y swings it forward and back, about z
twists it about its long axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .calibration import MIN_SAMPLES
from .calibration.excitation import check_excitation
from .calibration.model import Calibration
from .calibration.quality import N_REGIONS, coverage_counts, rotation_per_axis_deg
from .calibration.verdict import COVERAGE_GOOD, ROTATION_GOOD_DEG
from .errors import CalibrationRefused
from .recording import Recording
from .validation import STILL_RAD_S, smoothed_rate

SEGMENTS = ("head", "trunk", "pelvis", "upper arm", "forearm", "hand", "thigh", "shank", "foot")
SIDED_SEGMENTS = frozenset(SEGMENTS[3:])  # limbs have a left and a right

#: What to ask for, per segment, to rotate about body x, y and z.
MOTION_PHRASES: dict[str, tuple[str, str, str]] = {
    "head": ("tilt the head sideways, ear towards the shoulder", "nod the head, chin down and up",
             "turn the head left and right"),
    "trunk": ("bend the trunk sideways", "bend the trunk forward and back",
              "twist the trunk left and right"),
    "pelvis": ("tilt the pelvis sideways, hip up and down", "tilt the pelvis forward and back",
               "turn the pelvis left and right"),
    "upper arm": ("raise the arm out to the side and lower it", "swing the arm forward and back",
                  "rotate the arm inwards and outwards"),
    "forearm": ("tilt the forearm sideways", "bend and stretch the elbow",
                "turn the palm up and down"),
    "hand": ("tilt the hand towards the thumb and the little finger",
             "bend the wrist up and down", "turn the palm up and down"),
    "thigh": ("lift the leg out to the side", "swing the leg forward and back",
              "turn the knee in and out"),
    "shank": ("tilt the shank sideways", "bend and stretch the knee",
              "turn the foot in and out from the knee"),
    "foot": ("roll the foot onto its inner and outer edge", "point and flex the foot",
             "turn the toes in and out"),
}

#: The live targets are the quality rules' "pass" limits: rotation (integral of |w_i| dt)
#: about each body axis, and the share of the 100 sphere regions the field visited.
ROTATION_TARGET_DEG = ROTATION_GOOD_DEG
COVERAGE_TARGET_PERCENT = COVERAGE_GOOD
HOLD_STILL_S = 2.0


def instructions(segment: str) -> str:
    """The text the operator reads aloud before the calibration motion: one line a phase."""
    x, y, z = MOTION_PHRASES[segment]
    return ("Keep the sensor strapped on, away from metal. Move slowly, back and forth, "
            f"about 10 seconds each:\n1. {x.capitalize()}.\n2. {y.capitalize()}.\n"
            f"3. {z.capitalize()}.\n4. All three together, as if drawing circles.")


@dataclass
class Guidance:
    """What the motion so far achieved, and what is still missing."""

    duration_s: float
    rotation_deg: np.ndarray        # about body x, y, z
    rotation_fraction: np.ndarray   # of ROTATION_TARGET_DEG, clipped to 1
    coverage: np.ndarray            # samples per sphere region (N_REGIONS)
    covered_percent: float
    can_calibrate: bool
    reason: str                     # why not, when it cannot (the refusal's message)
    ready: bool
    hint: str                       # the next thing to ask the athlete


def calibration_refusal(recording: Recording) -> str:
    """The reason the recording cannot be calibrated yet, or "" when it can."""
    if len(recording) < MIN_SAMPLES:
        return f"only {len(recording)} samples so far: keep moving"
    try:
        check_excitation(recording)
    except CalibrationRefused as exc:
        return str(exc)
    return ""


def assess(recording: Recording, segment: str,
           calibration: Calibration | None = None) -> Guidance:
    """Guidance for the calibration motion recorded so far on ``segment``.

    Field directions need a calibration (raw readings are off-centre by the hard iron): pass
    the live one; without it the coverage stays empty and readiness waits for it.
    """
    rotation = rotation_per_axis_deg(recording) if len(recording) > 1 else np.zeros(3)
    fraction = np.clip(rotation / ROTATION_TARGET_DEG, 0.0, 1.0)
    field = recording.field_mag  # a lower-rate magnetometer fills only some rows
    counts = (coverage_counts(calibration.apply(field)) if calibration and len(field)
              else np.zeros(N_REGIONS, dtype=int))
    covered = float(100.0 * np.mean(counts > 0))
    reason = calibration_refusal(recording)
    ready = not reason and fraction.min() >= 1.0 and covered >= COVERAGE_TARGET_PERCENT
    return Guidance(recording.duration, rotation, fraction, counts, covered, not reason, reason,
                    ready, _hint(segment, fraction, covered, ready))


def _hint(segment: str, fraction: np.ndarray, covered: float, ready: bool) -> str:
    if ready:
        return "Enough motion recorded: you can stop now."
    if fraction.min() < 1.0:
        axis = int(np.flatnonzero(fraction < 1.0)[0])  # in the order the instructions give
        phrase = MOTION_PHRASES[segment][axis]
        return phrase[0].upper() + phrase[1:] + "."
    return ("Combine the three motions, as if drawing circles, to point the sensor in new "
            f"directions ({covered:.0f} % of {COVERAGE_TARGET_PERCENT:.0f} % covered).")


def still_seconds(recording: Recording, threshold_rad_s: float = STILL_RAD_S) -> float:
    """How long the segment has been still at the end of the recording (0 when moving now)."""
    if len(recording) < 2:
        return 0.0
    moving = smoothed_rate(recording) >= threshold_rad_s
    if moving[-1]:
        return 0.0
    last_move = len(moving) - 1 - int(np.argmax(moving[::-1])) if moving.any() else 0
    return float(recording.time[-1] - recording.time[last_move])
