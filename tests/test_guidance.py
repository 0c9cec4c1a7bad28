"""Live guidance (Qt-free): readiness, the hint naming the missing motion, stillness, and the
pass/warn/fail verdicts on quality numbers."""

from __future__ import annotations

import numpy as np
import pytest

from magcal.calibration import calibrate
from magcal.guidance import (HOLD_STILL_S, MOTION_PHRASES, ROTATION_TARGET_DEG, SEGMENTS,
                             assess, instructions, quality_verdicts,
                             still_seconds)
from magcal.simulate import SimulationConfig, simulate


@pytest.fixture(scope="module")
def motion():
    """The scripted calibration motion: still 3 s, then about x, y, z in turn, then all."""
    recording, _ = simulate(SimulationConfig(duration_s=60.0, rate_hz=100.0), seed=2)
    return recording


def at(recording, seconds):
    return recording.slice(0, int(seconds * recording.rate_hz))


def test_every_segment_has_instructions_naming_its_three_motions():
    for segment in SEGMENTS:
        text = instructions(segment)
        assert all(phrase.capitalize() in text for phrase in MOTION_PHRASES[segment])


def test_still_start_is_not_calibratable_and_asks_for_the_first_motion(motion):
    guidance = assess(at(motion, 2.5), "forearm")
    assert not guidance.can_calibrate and not guidance.ready
    assert "hardly moved" in guidance.reason
    assert guidance.hint == "Tilt the forearm sideways."
    assert guidance.covered_percent == 0.0  # no calibration yet: no directions claimed


def test_after_one_axis_it_names_the_next_motion_and_the_refusal(motion):
    guidance = assess(at(motion, 14.0), "forearm")
    assert guidance.rotation_deg[0] >= ROTATION_TARGET_DEG
    assert guidance.rotation_fraction[1] < 0.1
    assert guidance.hint == "Bend and stretch the elbow."
    assert "rotation about one axis only (body x)" in guidance.reason
    assert not guidance.can_calibrate


def test_full_motion_with_live_calibration_is_ready(motion):
    live = calibrate(motion, method="1")
    guidance = assess(motion, "head", live)
    assert guidance.can_calibrate and guidance.ready, guidance.hint
    assert guidance.hint == "Enough motion recorded: you can stop now."
    assert np.all(guidance.rotation_fraction == 1.0)
    assert guidance.coverage.sum() == len(motion)
    assert 25.0 <= guidance.covered_percent <= 100.0


def test_stillness_counts_the_still_seconds_at_the_end(motion):
    assert still_seconds(at(motion, 2.5)) == pytest.approx(2.5, abs=0.1)
    assert still_seconds(at(motion, 2.5)) >= HOLD_STILL_S
    assert still_seconds(at(motion, 10.0)) == 0.0


def test_quality_verdicts_pass_good_and_fail_poor_numbers(motion):
    good = calibrate(motion, method="2").quality
    assert {v.verdict for v in quality_verdicts(good)} == {"pass"}
    poor = {**good, "field_norm_spread": 0.05, "rotation_deg": [500.0, 10.0, 500.0],
            "duration_s": 8.0}
    verdicts = {v.name: v for v in quality_verdicts(poor)}
    assert verdicts["field norm spread"].verdict == "fail"
    assert "metal" in verdicts["field norm spread"].reason
    assert verdicts["rotation per body axis"].verdict == "fail"
    assert "body y" in verdicts["rotation per body axis"].reason
    assert verdicts["duration"].verdict == "fail"
