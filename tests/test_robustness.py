"""The iterative methods accept good recordings of other worlds than the simulator's defaults
(issue 11): real recordings cut short, decimated, with a still stretch or a passing magnet,
and simulated units at other rates, noise and motion amplitudes. A few representative cases;
benchmarks/bench_robustness.py runs the whole grid."""

from dataclasses import replace

import numpy as np
import pytest

from magcal.accuracy import direction_error_summary, direction_errors_deg
from magcal.calibration import calibrate
from magcal.calibration.model import Calibration
from magcal.recording import load_recording
from magcal.simulate import SCENARIOS, add_disturbance, add_still, cut, decimate, simulate


@pytest.fixture(scope="module")
def phone(data_dir):
    return load_recording(data_dir / "phone_iPhone4S_calibration_d2.csv.gz")


def perturbed(phone, how: str):
    if how == "cut to 24 s":
        return cut(phone, 20.0, 24.0)
    if how == "50 Hz with a magnet":
        return add_disturbance(decimate(phone, 2), 30.0, 2.0, 0.5)
    return add_still(phone, 10.0)


@pytest.mark.parametrize("how", ["cut to 24 s", "50 Hz with a magnet", "still added"])
def test_paper_methods_accept_perturbed_real_recording(phone, how):
    recording = perturbed(phone, how)
    ellipsoid = calibrate(recording, "ellipsoid")  # the baseline calibrates it
    for method in ("1", "2"):
        result = calibrate(recording, method)  # must not be refused
        # about as consistent as the ellipsoid fit (which models the soft iron these cannot)
        assert result.quality["field_norm_spread"] < 1.5 * ellipsoid.quality["field_norm_spread"]
        # and close to it in direction: both see the same unit
        assert np.median(direction_errors_deg(result, ellipsoid)) < 3.0


def world(scenario: str, rate: float, amplitude: float, mag_noise: float, gyro_noise: float):
    config = replace(SCENARIOS[scenario], rate_hz=rate, motion_amplitude_scale=amplitude,
                     mag_noise_rel=mag_noise, gyro_noise=gyro_noise)
    recording, truth = simulate(config, seed=7)
    return recording, Calibration("truth", truth.offset, truth.soft_iron, truth.alignment)


@pytest.mark.parametrize("rate, amplitude, mag_noise, gyro_noise", [
    (50.0, 0.6, 0.01, 0.01),     # slow unit, gentle motion, noisy sensors
    (200.0, 1.4, 0.003, 0.002),  # fast unit, brisk motion, quiet sensors
])
def test_method2_accuracy_off_the_simulator_defaults(rate, amplitude, mag_noise, gyro_noise):
    recording, truth = world("paper", rate, amplitude, mag_noise, gyro_noise)
    method2 = direction_error_summary(calibrate(recording, "2"), truth)["median_deg"]
    refined = direction_error_summary(calibrate(recording, "refined"), truth)["median_deg"]
    assert method2 <= 0.12 and method2 <= 2.5 * refined


def test_method2_accepts_a_unit_its_model_cannot_fully_describe():
    # soft iron, gyro bias and lag: once refused as "still moving", now accepted with the
    # error of its model (the ellipsoid fit's size) and an uncertainty that includes the wander
    recording, truth = world("hard", 200.0, 1.19, 0.0074, 0.0094)
    result = calibrate(recording, "2")
    ellipsoid = calibrate(recording, "ellipsoid")
    error = direction_error_summary(result, truth)["median_deg"]
    assert error < direction_error_summary(ellipsoid, truth)["median_deg"] + 0.2
    if not result.diagnostics["converged"]:
        assert np.all(np.array(result.uncertainty["alignment_rotvec_deg"])
                      >= result.history["alignment_rotvec_sigma_deg"][-1])


def test_long_rest_before_the_motion_does_not_derail_the_paper_methods(data_dir):
    """BROAD's first 90 s begin with 40 s of rest; 10 s more made method 2 diverge and
    method 1 wander (no gyro bias in their model). The filters now skip long rest at the
    ends, and the result matches the one from the motion alone."""
    broad = load_recording(data_dir / "broad_02_distorted.csv.gz")
    start = broad.slice(0, int(90 * broad.rate_hz))
    rested = add_still(start, 10.0)
    for method in ("1", "2"):
        result = calibrate(rested, method)
        first, _ = result.quality["filtered_span_s"]
        assert first > 30.0  # the rest was left out of the filter...
        alone = calibrate(start, method)
        # ...and the extra rest changed nothing
        assert np.median(direction_errors_deg(result, alone)) < 0.05


def test_a_short_rest_is_kept(paper_sim):
    result = calibrate(paper_sim[0], "2")  # the simulated motion starts after 2 s of rest
    assert "filtered_span_s" not in result.quality
