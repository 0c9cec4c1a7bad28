"""What a verdict promises (CONTRACTS.md 3): pass within 1 deg, warn within 3 deg, else fail;
the motion checks belong to the recording; the gyro consistency grades any calibration."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from magcal.accuracy import direction_errors_deg
from magcal.calibration import calibrate
from magcal.calibration.consistency import gyro_consistency
from magcal.calibration.ellipsoid import ellipsoid_calibration
from magcal.calibration.model import Calibration
from magcal.calibration.quality import gaps_percent
from magcal.calibration.verdict import COVERAGE_GOOD, COVERAGE_POOR
from magcal.errors import CalibrationRefused
from magcal.geometry import zyz_deg
from magcal.resources import resource_path
from magcal.session import Session
from magcal.simulate import SimulationConfig, simulate

PROMISE = {"pass": 1.0, "warn": 3.0}


def misaligned_zyz(angle_deg: float, axis=(1.0, 0.4, -0.3)) -> tuple:
    axis = np.asarray(axis) / np.linalg.norm(axis)
    return tuple(zyz_deg(Rotation.from_rotvec(np.radians(angle_deg) * axis).as_matrix()))


def truth_of(truth) -> Calibration:
    return Calibration.from_dict(truth.calibration_dict(), method="truth")


def median_error(result: Calibration, truth) -> float:
    return float(np.median(direction_errors_deg(result, truth_of(truth))))


def check(result: Calibration, name: str) -> dict:
    return next(c for c in result.quality["checks"] if c["name"] == name)


def keeps_promise(verdict: str, error_deg: float) -> bool:
    return error_deg <= PROMISE.get(verdict, np.inf)


@pytest.fixture(scope="module")
def misaligned_45s():
    """A good 45 s recording (every axis swung, paper-like unit) with a 3 deg misalignment
    and an ordinary MEMS gyro bias: the walkthrough's ellipsoid was 4.1 deg off with pass."""
    config = SimulationConfig(duration_s=45.0, mag_alignment_zyz_deg=misaligned_zyz(3.0),
                              gyro_bias_deg_s=(0.6, -0.9, 0.7), mag_soft_iron_offdiag=0.02)
    return simulate(config, seed=4)


def test_the_ellipsoid_off_by_a_misalignment_does_not_pass(misaligned_45s):
    recording, truth = misaligned_45s
    result = calibrate(recording, "ellipsoid")
    error = median_error(result, truth)
    assert error > 1.0  # the misalignment its model cannot represent
    assert result.quality["verdict"] in ("warn", "fail")
    assert keeps_promise(result.quality["verdict"], error)
    adequacy = check(result, "model adequacy")
    assert adequacy["verdict"] != "pass" and "no alignment" in adequacy["message"]
    assert adequacy["value"] == pytest.approx(3.0, abs=0.6)  # the misalignment, measured


def test_method_1_off_by_degrees_no_longer_passes(misaligned_45s):
    recording, truth = misaligned_45s
    result = calibrate(recording, "1")
    error = median_error(result, truth)
    assert error > 1.0
    assert result.quality["verdict"] != "pass" and keeps_promise(result.quality["verdict"], error)


def test_gyro_consistency_measures_the_direction_error_of_any_calibration(paper_sim):
    recording, truth, true_cal = paper_sim
    exact = gyro_consistency(recording, true_cal)
    assert exact.error_deg < 0.5 and exact.misalignment_deg < 0.5
    turned = true_cal.copy()
    extra = Rotation.from_rotvec(np.radians([2.0, 0.0, 0.0])).as_matrix()
    turned.alignment = extra @ true_cal.alignment  # the field turned by 2 deg in the body
    seen = gyro_consistency(recording, turned)
    actual = float(np.median(direction_errors_deg(turned, true_cal)))
    assert seen.misalignment_deg == pytest.approx(2.0, abs=0.3)
    assert abs(seen.error_deg - actual) < 3 * seen.error_sigma_deg + 0.3
    np.testing.assert_allclose(np.degrees(exact.gyro_bias_rad_s), truth.config.gyro_bias_deg_s,
                               atol=0.1)


@pytest.fixture(scope="module")
def narrow_recording():
    """12 s of small swings, mostly roll, with a noisy magnetometer: few field directions.
    The ellipsoid's wrong soft iron spreads its own field over far more of the sphere than
    the recording visited."""
    config = SimulationConfig(duration_s=12.0, still_s=1.0, mag_noise_rel=0.03,
                              motion_amplitude_scale=(0.3, 0.1, 0.1))
    recording, _ = simulate(config, seed=7)
    return recording


def test_coverage_is_the_recordings_and_fails_every_method(narrow_recording):
    own = 100.0 - gaps_percent(ellipsoid_calibration(narrow_recording.mag).apply(
        narrow_recording.mag))
    session = Session(narrow_recording).run()
    coverage = [check(c, "field directions covered") for c in session.calibrations.values()]
    assert coverage and all(c == session.motion_checks[0] for c in coverage)  # one for all
    assert own >= COVERAGE_GOOD  # the old check, on the ellipsoid's own field, passed it
    assert coverage[0]["value"] < COVERAGE_POOR and coverage[0]["verdict"] == "fail"
    assert all(r.verdict in ("fail", "refused") for r in session.results.values())
    advice = session.recommendation()
    assert advice.method is None and "field directions covered" in advice.reason


def test_the_recommendation_does_not_flip_on_coverage(paper_sim):
    session = Session(paper_sim[0]).run()
    motion = session.motion_checks
    assert [c["name"] for c in motion] == ["field directions covered", "rotation per body axis",
                                           "time in motion"]
    for calibration in session.calibrations.values():
        assert calibration.quality["checks"][:3] == motion  # identical for every method
    advice = session.recommendation()
    best = min(session.results.values(), key=lambda r: ("pass", "warn", "fail",
                                                        "refused").index(r.verdict))
    assert session.results[advice.method].verdict == best.verdict


def test_pure_rest_claims_no_coverage():
    recording, _ = simulate(SimulationConfig(motion="static", duration_s=60.0), seed=3)
    session = Session(recording).run()
    for result in session.results.values():
        if result.calibration is None:
            assert "100 %" not in result.refusal
            continue
        coverage = check(result.calibration, "field directions covered")
        assert coverage["value"] < COVERAGE_POOR and result.verdict == "fail"
        assert check(result.calibration, "time in motion")["verdict"] == "fail"
    assert session.recommendation().method is None


# -- issue 19, fault 10: the profile's numbers stand on their own --------------------------------

def test_every_check_carries_its_unit_and_fail_limit(paper_sim):
    quality = calibrate(paper_sim[0], "refined").quality
    for c in quality["checks"]:
        assert c["unit"] and c["fail_limit"] is not None, c
    residual = next(c for c in quality["checks"] if c["name"] == "residual RMS")
    assert residual["value"] == quality["residual_rms"]  # one unit, stated
    assert residual["unit"] == "fraction of the field"


def test_rate_is_written_rounded(paper_sim):
    recording = paper_sim[0]
    assert recording.rate_hz != 100.0  # what the time column's floating point gives
    assert calibrate(recording, "ellipsoid").quality["rate_hz"] == 100.0


def test_samples_left_out_message_is_a_sentence(paper_sim):
    recording = paper_sim[0].slice(0)
    recording.mag = recording.mag.copy()  # slice(0) shares the arrays
    recording.mag[3000:3100] += 400.0  # a magnet passing: the refined method leaves it out
    left_out = check(calibrate(recording, "refined"), "samples left out")
    assert left_out["message"].count("left out") == 1 and left_out["unit"] == "%"


def test_quality_numbers_are_explained_in_the_schema():
    schema = json.loads(resource_path("profile.schema.json").read_text())
    quality = schema["properties"]["quality"]["properties"]
    for key in ("gaps_percent", "rotation_axis_spread", "residual_rms", "rate_hz"):
        assert quality[key]["description"]
    assert "field_thickness" in quality["excitation"]["description"]
    assert {"unit", "fail_limit"} <= set(quality["checks"]["items"]["properties"])


def test_a_refused_motion_names_its_cause_not_coverage():
    recording, _ = simulate(SimulationConfig(motion="static", duration_s=20.0), seed=0)
    with pytest.raises(CalibrationRefused) as info:
        calibrate(recording, "ellipsoid")
    assert "covered" not in str(info.value)
