"""The paper's methods through a MEMS gyro bias (issue 18): the bias estimated from still
stretches and from the motion, removed before methods 1 and 2, written into the profile; and
recordings no method can calibrate refused up front with the motion check's message."""

import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from magcal.accuracy import direction_errors_deg
from magcal.calibration import calibrate, prepare
from magcal.calibration.ellipsoid import ellipsoid_calibration
from magcal.calibration.gyro_bias import GyroBias, estimate_gyro_bias, still_samples
from magcal.calibration.model import Calibration
from magcal.errors import CalibrationRefused
from magcal.profile import build_profile, validate_profile
from magcal.recording import load_recording
from magcal.session import Session
from magcal.simulate import SCENARIOS, cut, simulate

BIAS_DEG_S = (1.2, -0.7, 1.7)


def world(scenario="paper", bias=BIAS_DEG_S, seed=4, **kw):
    config = replace(SCENARIOS[scenario], **{"duration_s": 30.0, "gyro_bias_deg_s": bias, **kw})
    recording, truth = simulate(config, seed=seed)
    return recording, Calibration("truth", truth.offset, truth.soft_iron, truth.alignment)


def median_error(calibration, truth) -> float:
    return float(np.median(direction_errors_deg(calibration, truth)))


def without_removal(prepared):
    """The paper's methods as printed: no bias, no lag."""
    return replace(prepared, gyro_bias=GyroBias(np.zeros(3), np.zeros(3), "none"))


def test_still_stretch_gives_the_bias_to_a_few_hundredths():
    recording, _ = world(still_s=3.0)
    still = still_samples(recording)
    t = recording.time - recording.time[0]
    assert np.count_nonzero(still[t < 3.0]) * recording.sample_period >= 2.0
    assert np.count_nonzero(still[t > 4.0]) == 0  # never during the motion
    bias = estimate_gyro_bias(recording, ellipsoid_calibration(recording.mag), still)
    assert bias.source == "still and motion"
    np.testing.assert_allclose(np.degrees(bias.rad_s), BIAS_DEG_S, atol=0.1)
    assert np.all(np.degrees(bias.sigma_rad_s) < 0.06)


@pytest.mark.parametrize("scenario", ["paper", "hard"])
def test_motion_alone_gives_the_bias_and_the_lag(scenario):
    """No still stretch: the field must turn as the bias-corrected gyro says. The hard
    scenario's 2 deg misalignment, 3 % soft iron and 10 ms lag left by the ellipsoid start
    are estimated with it."""
    recording, _ = world(scenario, still_s=0.0)
    bias = estimate_gyro_bias(recording, ellipsoid_calibration(recording.mag))
    assert bias.source == "motion"
    error = np.degrees(bias.rad_s) - BIAS_DEG_S
    sigma = np.degrees(bias.sigma_rad_s)
    assert np.all(np.abs(error) < 3.5 * sigma) and np.all(sigma < 0.15)
    expected_lag = SCENARIOS[scenario].mag_lag_s
    assert abs(bias.lag_s - expected_lag) < 0.002


@pytest.mark.parametrize("still_s", [3.0, 0.0])
def test_methods_1_and_2_with_bias_match_their_bias_free_result(still_s):
    """0.7-1.7 deg/s of bias once left method 2 4.3 deg and method 1 6.0 deg off."""
    biased, truth = world(still_s=still_s)
    clean, _ = world(bias=(0.0, 0.0, 0.0), still_s=still_s)
    for method in ("1", "2"):
        with_bias = median_error(calibrate(biased, method), truth)
        without = median_error(calibrate(clean, method), truth)
        assert abs(with_bias - without) < 0.05, (method, with_bias, without)


def test_hard_recording_with_bias_is_no_longer_refused_by_method_2():
    """0.7 deg/s bias, 3 % soft iron, 10 ms lag: the refused walkthrough case."""
    recording, truth = world("hard", bias=(0.7, -0.7, 0.7), seed=0, still_s=0.0,
                             motion_amplitude_scale=0.6, duration_s=20.0)
    result = calibrate(recording, "2")
    assert result.quality["verdict"] in ("pass", "warn")
    np.testing.assert_allclose(np.degrees(result.gyro_bias_rad_s), 0.7 * np.array([1, -1, 1]),
                               atol=0.4)
    assert median_error(result, truth) < 2.5  # its model's floor here: 1.59 (soft iron)


def test_bias_and_its_sigma_go_into_the_profile(paper_sim):
    recording, _, _ = paper_sim
    result = calibrate(recording, "2")
    profile = build_profile(result)
    validate_profile(profile)
    assert len(profile["calibration"]["gyro_bias_rad_s"]) == 3
    assert len(profile["uncertainty"]["gyro_bias_rad_s"]) == 3
    assert "time_offset_s" in profile["calibration"]
    assert result.diagnostics["gyro_bias"]["source"] == "still and motion"


def test_real_phone_recording_with_added_bias_calibrates_with_methods_1_and_2(data_dir):
    """24 s of a real phone calibration with 1.4 deg/s added about z."""
    recording = cut(load_recording(data_dir / "phone_iPhone4S_calibration_d2.csv.gz"), 20, 24)
    biased = recording.slice(0)
    biased.gyr = recording.gyr + np.radians([0.0, 0.0, 1.4])
    base, prepared = prepare(recording), prepare(biased)
    found = np.degrees(prepared.gyro_bias.rad_s - base.gyro_bias.rad_s)
    np.testing.assert_allclose(found, [0.0, 0.0, 1.4], atol=0.05)
    for method in ("1", "2"):
        result = calibrate(biased, method, prepared=prepared)
        same = calibrate(recording, method, prepared=base)
        difference = direction_errors_deg(result, same)
        assert np.median(difference) < 0.1
        assert result.quality["verdict"] != "fail"


def rest(bias=(0.3, -0.5, 1.4)):
    """A unit lying still for a minute: its gyro reads the bias and noise (60-100 deg of
    apparent rotation), its magnetometer noise around one reading."""
    return world(motion="static", bias=bias, duration_s=60.0)[0]


def one_axis():
    return world(motion="yaw-only", bias=(1.5, 0.4, 0.0))[0]


@pytest.mark.parametrize(("recording", "cause", "message"), [
    (rest, "static", "the segment hardly moved (0 deg of rotation in 60 s)"),
    (one_axis, "single-axis-rotation", "rotation about one axis only (body z)")])
def test_session_refuses_up_front_with_the_motion_message(recording, cause, message):
    session = Session(recording())
    refusal = session.motion_refusal()
    assert refusal is not None and refusal.cause == cause and message in str(refusal)
    session.run()
    for result in session.results.values():  # every method, the ellipsoid too
        assert result.calibration is None and result.refusal == str(refusal)


def test_rich_motion_has_no_motion_refusal(paper_sim):
    assert Session(paper_sim[0]).motion_refusal() is None


@pytest.mark.parametrize(("recording", "message"), [
    (rest, "the segment hardly moved"), (one_axis, "rotation about one axis only")])
def test_cli_refuses_rest_and_one_axis_motion_with_exit_3(recording, message, tmp_path):
    recording().save(tmp_path / "rec.csv")
    for method in ("2", "ellipsoid"):
        out = subprocess.run([sys.executable, "-m", "magcal", "calibrate",
                              str(tmp_path / "rec.csv"), "--method", method,
                              "-o", str(tmp_path / "p.json")],
                             capture_output=True, text=True, timeout=240)
        assert out.returncode == 3
        assert message in out.stderr and len(out.stderr.strip().splitlines()) == 1
        assert not (tmp_path / "p.json").exists()


def test_paper_methods_as_printed_are_what_the_bias_broke(data_dir):
    """The regression this guards: without the removal, a real 24 s phone cut with 1.5 deg/s
    about z leaves method 2 far from its bias-free result; with it, equal."""
    path = data_dir / "phone_more" / "phone_Nexus5_d4_calibration.csv.gz"
    recording = cut(load_recording(path), 3.5, 24)
    biased = recording.slice(0)
    biased.gyr = recording.gyr + np.radians([0.0, 0.0, 1.5])
    reference = calibrate(recording, "2")
    prepared = prepare(biased)
    try:
        printed = calibrate(biased, "2", prepared=without_removal(prepared))
        printed_difference = float(np.median(direction_errors_deg(printed, reference)))
    except CalibrationRefused:
        printed_difference = np.inf
    now = float(np.median(direction_errors_deg(calibrate(biased, "2", prepared=prepared),
                                               reference)))
    assert now < 0.1 < printed_difference


def test_bias_from_the_motion_with_a_lower_rate_magnetometer():
    """Rows without a field sample (NaN, CONTRACTS 2): windows end on rows that have one."""
    recording, _ = world(still_s=0.0)
    recording.mag[np.arange(len(recording)) % 4 != 0] = np.nan
    start = ellipsoid_calibration(recording.mag[::4])
    bias = estimate_gyro_bias(recording, start)
    assert bias.source == "motion"
    np.testing.assert_allclose(np.degrees(bias.rad_s), BIAS_DEG_S, atol=0.3)


def test_too_short_for_any_estimate_removes_nothing():
    recording, truth = world(still_s=0.0, duration_s=1.0)
    bias = estimate_gyro_bias(recording, truth)
    assert bias.source == "none" and not np.any(bias.rad_s) and bias.lag_s == 0.0
    assert np.all(np.degrees(bias.sigma_rad_s) >= 5.0)  # says it knows nothing


def test_a_quiet_steady_turn_is_not_a_still_stretch(data_dir):
    """At 50 Hz the noisy phone magnetometer hid a steady 20 deg/s turn within its noise: taken
    for rest, it gave a -20 deg/s "bias" that made methods 1 and 2 diverge."""
    from magcal.simulate import decimate

    recording = decimate(load_recording(
        data_dir / "phone_more" / "phone_iPhone4S_d4_calibration.csv.gz"), 2)
    still = still_samples(recording)
    if still.any():
        assert np.degrees(np.abs(recording.gyr[still].mean(axis=0))).max() < 5.0
    for method in ("1", "2"):
        calibrate(recording, method)  # no longer refused
