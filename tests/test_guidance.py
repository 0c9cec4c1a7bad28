"""Live guidance (Qt-free): readiness, the hint naming the missing motion, stillness, and the
coverage of field directions (checked against directions known independently)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from magcal.calibration import calibrate
from magcal.calibration.model import Calibration
from magcal.geometry import fibonacci_sphere
from magcal.guidance import (
    HOLD_STILL_S,
    MOTION_PHRASES,
    N_REGIONS,
    ROTATION_TARGET_DEG,
    SEGMENTS,
    assess,
    instructions,
    still_seconds,
)
from magcal.simulate import SimulationConfig, simulate


@pytest.fixture(scope="module")
def simulated():
    """The scripted calibration motion: still 3 s, then about x, y, z in turn, then all."""
    return simulate(SimulationConfig(duration_s=60.0, rate_hz=100.0), seed=2)


@pytest.fixture(scope="module")
def motion(simulated):
    return simulated[0]


@pytest.fixture(scope="module")
def paper_truth(simulated):
    return simulated[1]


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
    assert 25.0 <= guidance.covered_percent <= 100.0


def test_coverage_counts_the_samples_pointing_into_each_region(motion):
    """Readings made from known field directions (region centres, and points jittered inside
    the regions) under a known calibration: the counts are the numbers put there."""
    soft_iron = np.array([[250.0, 8.0, -5.0], [8.0, 210.0, 3.0], [-5.0, 3.0, 260.0]])
    calibration = Calibration("known", np.array([-1000.0, -870.0, -1100.0]), soft_iron)
    centres = fibonacci_sphere(N_REGIONS)
    rng = np.random.default_rng(5)
    chosen = rng.choice(N_REGIONS, size=30, replace=False)
    placed = rng.integers(1, 40, size=len(chosen))
    jitter = 0.02  # rad; neighbouring centres are ~0.35 rad apart
    directions = np.concatenate([centres[i] + jitter * rng.standard_normal((n, 3))
                                 for i, n in zip(chosen, placed, strict=True)])
    recording = at(motion, len(directions) / motion.rate_hz)
    recording.mag = (directions / np.linalg.norm(directions, axis=1, keepdims=True)
                     ) @ soft_iron.T + calibration.offset
    guidance = assess(recording, "head", calibration)
    expected = np.zeros(N_REGIONS, dtype=int)
    expected[chosen] = placed
    np.testing.assert_array_equal(guidance.coverage, expected)
    assert guidance.covered_percent == pytest.approx(100.0 * len(chosen) / N_REGIONS)


def test_coverage_of_the_simulated_motion_matches_its_true_field_directions(motion, paper_truth):
    """The live calibration's coverage against the one from the simulator's own field
    directions (reference orientation and world field): the same regions, nearly the same
    counts (samples on a region border may fall either side)."""
    live = calibrate(motion, method="2")
    true_body = (Rotation.from_quat(motion.ref_quat[:, [1, 2, 3, 0]]).inv()
                 .apply(paper_truth.field_world))
    centres = fibonacci_sphere(N_REGIONS)
    true_counts = np.bincount(np.argmax(true_body @ centres.T, axis=1), minlength=N_REGIONS)
    coverage = assess(motion, "head", live).coverage
    moved = np.abs(coverage - true_counts).sum() / 2
    assert moved <= 0.03 * len(motion), moved
    assert np.sum((coverage > 0) != (true_counts > 0)) <= 2  # a border sample may add a region


def test_stillness_counts_the_still_seconds_at_the_end(motion):
    assert still_seconds(at(motion, 2.5)) == pytest.approx(2.5, abs=0.1)
    assert still_seconds(at(motion, 2.5)) >= HOLD_STILL_S
    assert still_seconds(at(motion, 10.0)) == 0.0
