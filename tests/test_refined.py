"""The refined method on simulated recordings: accuracy, nuisances found, honest 1-sigma,
robustness to a local disturbance."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.stats import chi2

from magcal.accuracy import direction_error_summary
from magcal.calibration import calibrate
from magcal.calibration.model import Calibration
from magcal.profile import build_profile, validate_profile
from magcal.simulate import SCENARIOS, simulate


def truth_calibration(truth) -> Calibration:
    return Calibration("truth", truth.offset, truth.soft_iron, truth.alignment)


def nees(result, truth) -> float:
    k = truth.soft_iron @ truth.alignment.T
    true = np.concatenate([k.ravel(), truth.offset, truth.gyro_bias, [truth.config.mag_lag_s]])
    error = np.array(list(result.diagnostics["parameters"].values())) - true
    return float(error @ np.linalg.solve(np.array(result.diagnostics["parameter_covariance"]),
                                         error))


@pytest.fixture(scope="module")
def hard():
    recording, truth = simulate(SCENARIOS["hard"], seed=0)
    return recording, truth, calibrate(recording, "refined")


def test_hard_scenario_accuracy_beats_method_2(hard):
    recording, truth, refined = hard
    error = direction_error_summary(refined, truth_calibration(truth))["median_deg"]
    paper = direction_error_summary(calibrate(recording, "2"), truth_calibration(truth))
    assert error < 0.1
    assert error * 5 < paper["median_deg"]


def test_finds_gyro_bias_and_magnetometer_lag(hard):
    _, truth, refined = hard
    assert refined.diagnostics["time_offset_s"] == pytest.approx(0.010, abs=5e-4)
    np.testing.assert_allclose(refined.diagnostics["gyro_bias_rad_s"], truth.gyro_bias,
                               atol=np.radians(0.05))  # 10 % of the bias


def test_profile_keeps_a_rotation_and_valid_uncertainty(hard):
    _, _, refined = hard
    np.testing.assert_allclose(refined.alignment @ refined.alignment.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(refined.soft_iron, refined.soft_iron.T, atol=1e-9)
    validate_profile(build_profile(refined))
    assert all(s > 0 for s in refined.uncertainty["offset"])
    assert refined.uncertainty["time_offset_s"] < 1e-3


@pytest.mark.parametrize("config", [
    replace(SCENARIOS["hard"], duration_s=40.0),
    # 4x the gyro noise: the random walk of the predicted directions then rivals the
    # magnetometer noise, and a covariance ignoring it is ~7x too optimistic
    replace(SCENARIOS["hard"], duration_s=30.0, gyro_noise=0.04)],
    ids=["hard", "noisy-gyro"])
def test_uncertainty_is_honest_on_most_seeds(config):
    """NEES of the 16 global parameters within its 95 % chi-square band in most seeds."""
    low, high = chi2.ppf([0.025, 0.975], df=16)
    values = [nees(calibrate(rec, "refined"), truth)
              for rec, truth in (simulate(config, seed) for seed in (1, 2, 3))]
    assert sum(low <= v <= high for v in values) >= 2, values
    assert all(v < chi2.ppf(0.999, df=16) for v in values), values


def test_magnet_bump_is_rejected_and_counted():
    recording, truth = simulate(SCENARIOS["paper"], seed=3)
    t = recording.time
    bump = np.exp(-0.5 * ((t - 30.0) / 0.5) ** 2)[:, None] * np.array([0.4, -0.3, 0.2])
    recording.mag = recording.mag + bump * np.mean(np.diag(truth.soft_iron))
    result = calibrate(recording, "refined")
    rejected = result.diagnostics["rejected_samples"]
    assert 50 < rejected["total"] < 600
    assert result.quality["rejected_samples"] == rejected["total"]
    disturbed = np.abs(t - 30.0) < 1.0  # where the bump exceeds ~5 % of the field
    assert disturbed.sum() <= rejected["total"] + 100
    assert direction_error_summary(result, truth_calibration(truth))["median_deg"] < 0.1
