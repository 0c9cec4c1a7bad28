"""Recovery of the simulator's truth by the paper's methods and the ellipsoid baseline."""

import re

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from magcal.accuracy import direction_error_summary
from magcal.calibration import calibrate
from magcal.calibration.ellipsoid import fit_ellipsoid
from magcal.calibration.excitation import check_excitation
from magcal.calibration.kondo import KondoSettings, run_kondo
from magcal.errors import CalibrationRefused, InputError
from magcal.geometry import fibonacci_sphere, from_zyz_deg, zyz_deg
from magcal.simulate import SimulationConfig, simulate


def test_ellipsoid_fit_is_exact_on_noise_free_ellipsoid():
    soft_iron = np.array([[2.0, 0.1, 0.0], [0.1, 1.5, 0.05], [0.0, 0.05, 1.2]])
    offset = np.array([3.0, -1.0, 0.5])
    raw = fibonacci_sphere(500) @ soft_iron.T + offset
    b, s = fit_ellipsoid(raw)
    np.testing.assert_allclose(b, offset, atol=1e-8)
    np.testing.assert_allclose(s, soft_iron, atol=1e-8)  # symmetric S is identifiable


@pytest.mark.parametrize("init", ["auto", "nominal"])
def test_method2_recovers_truth(paper_sim, init):
    recording, truth, true_cal = paper_sim
    cal = calibrate(recording, "2", init=init)
    err = direction_error_summary(cal, true_cal)
    assert err["median_deg"] < 0.15 and err["max_deg"] < 0.4
    sigma = cal.uncertainty
    # within 5 sigma of the truth (and sigmas are small but not absurdly so)
    tolerance = 5 * np.array(sigma["sensitivity"]) + 0.5
    assert np.all(np.abs(cal.sensitivity - truth.sensitivity) < tolerance)
    assert np.all(np.abs(cal.offset - truth.offset) < 5 * np.array(sigma["offset"]) + 0.5)
    rotation_error = np.degrees(np.arccos((np.trace(cal.alignment.T @ truth.alignment) - 1) / 2))
    assert rotation_error < 0.1
    assert cal.method == "kondo-2" and cal.diagnostics["init"] == init


def test_method1_cannot_model_misalignment_but_fits(paper_sim):
    recording, truth, true_cal = paper_sim
    cal = calibrate(recording, "1")
    np.testing.assert_array_equal(cal.alignment, np.eye(3))
    np.testing.assert_allclose(cal.sensitivity, truth.sensitivity, rtol=0.02)
    err = direction_error_summary(cal, true_cal)
    assert 0.5 < err["median_deg"] < 2.5  # bounded below by the 1.6 deg misalignment


def test_method1_recovers_truth_without_misalignment():
    recording, truth = simulate(SimulationConfig(mag_alignment_zyz_deg=(0, 0, 0)), seed=3)
    cal = calibrate(recording, "1")
    np.testing.assert_allclose(cal.sensitivity, truth.sensitivity, rtol=2e-3)
    np.testing.assert_allclose(cal.offset, truth.offset, atol=1.0)


def test_history_and_diagnostics_cover_every_parameter(paper_sim):
    cal = calibrate(paper_sim[0], "2")
    h = cal.history
    n = len(h["time_s"])
    assert n > 100 and np.all(np.diff(h["time_s"]) > 0)
    for key in ("sensitivity", "offset", "alignment_rotvec_deg", "sensitivity_sigma"):
        assert h[key].shape == (n, 3) and np.all(np.isfinite(h[key]))
    assert h["pass"][-1] == len(cal.diagnostics["passes"]) >= 2
    # the sigma bands shrink while the filter learns
    assert np.all(h["offset_sigma"][-1] < h["offset_sigma"][0] / 10)
    assert 1 < cal.diagnostics["nis_mean"] < 10


def test_quality_numbers(paper_sim):
    q = calibrate(paper_sim[0], "2").quality
    assert q["samples"] == 6000 and q["duration_s"] == pytest.approx(59.99)
    assert q["residual_rms"] < 0.01 and q["field_norm_spread"] < 0.01
    assert 0 <= q["gaps_percent"] < 35
    assert min(q["rotation_deg"]) > 500


def test_zyz_reporting_round_trip():
    for angles in [(-1.57, -0.83, 0.23), (25, 1.6, -23.8), (10, -5, 3)]:
        np.testing.assert_allclose(zyz_deg(from_zyz_deg(angles)), angles, atol=1e-9)


@pytest.mark.parametrize("motion, cause", [("static", "static"),
                                           ("yaw-only", "single-axis-rotation"),
                                           ("single-plane", "single-axis-rotation")])
def test_degenerate_motion_is_refused(motion, cause):
    recording, _ = simulate(SimulationConfig(motion=motion, duration_s=20), seed=0)
    for method in ("1", "2", "ellipsoid"):
        with pytest.raises(CalibrationRefused) as info:
            calibrate(recording, method)
        assert info.value.cause == cause


def _named_history(message: str) -> tuple[str, list[float]]:
    """The parameter a no-convergence refusal names and the values it shows."""
    named = re.search(r"(G[xyz]|B[xyz]|alignment [xyz]) went ((?:-?[\d.]+, )+-?[\d.]+)", message)
    assert named, message
    return named.group(1), [float(v) for v in named.group(2).split(", ")]


def test_far_start_that_cannot_settle_is_refused(paper_sim):
    recording, truth, _ = paper_sim
    check_excitation(recording)  # the motion is good: the refusal must come from the filter
    tight = KondoSettings(max_passes=2, far_start_annealing=(100.0, 1.0))
    with pytest.raises(CalibrationRefused) as info:
        calibrate(recording, "2", init="nominal", settings=tight)
    message = str(info.value)
    assert info.value.cause == "no-convergence"
    _, values = _named_history(message)
    assert len(values) == 3 and "over passes 1-3" in message
    # it really was still travelling: the shown values differ by more than 1 % of the field
    assert np.ptp(values) > 0.01 * truth.sensitivity.mean()
    assert "--init auto" in message and "--init nominal" not in message
    assert "more than 2 passes" in message


def test_auto_start_refusal_does_not_ask_for_auto(paper_sim):
    recording, truth, _ = paper_sim
    with pytest.raises(CalibrationRefused) as info:
        calibrate(recording, "2", settings=KondoSettings(max_passes=1, min_passes=1))
    message = str(info.value)
    name, values = _named_history(message)
    assert "--init auto" not in message and info.value.cause == "no-convergence"
    # one pass moved the alignment from the start (identity) to about the truth's 1.3 deg
    assert name == "alignment z" and values[0] == 0.0
    true_rotvec = np.degrees(Rotation.from_matrix(truth.alignment).as_rotvec())
    assert values[-1] == pytest.approx(true_rotvec[2], abs=0.1)


def test_unsettled_but_determined_estimate_widens_its_uncertainty(paper_sim):
    recording, truth, true_cal = paper_sim
    never = KondoSettings(max_passes=3, converged_sigma=1e-6, converged_relative=0.0)
    cal = calibrate(recording, "2", settings=never)  # never settles, but barely moves
    assert cal.diagnostics["converged"] is False
    assert calibrate(recording, "2").diagnostics["converged"] is True
    assert direction_error_summary(cal, true_cal)["median_deg"] < 0.1
    # the last passes' wander is added to the filter's own 1-sigma (its history's last row)
    for key in ("sensitivity", "offset"):
        reported, filtered = np.array(cal.uncertainty[key]), cal.history[f"{key}_sigma"][-1]
        assert np.all(reported >= filtered * 0.999) and np.any(reported > filtered * 1.01)
    assert np.all(np.abs(cal.offset - truth.offset) < 5 * np.array(cal.uncertainty["offset"]))


def test_divergence_is_named(paper_sim):
    recording, truth, _ = paper_sim
    recording = recording.slice(0, 2000)
    recording.mag = recording.mag.copy()
    recording.mag[1500:] += 5e5  # a wildly wrong reading stream, past the excitation checks
    with pytest.raises(CalibrationRefused) as info:
        run_kondo(recording, 1, truth.sensitivity, truth.offset, init="auto",
                  init_sigma_rel=0.1, settings=KondoSettings(mag_noise=0.01))
    assert "diverged" in str(info.value) and info.value.cause in {
        "exploding-innovations", "nonphysical-sensitivity", "non-finite-state",
        "covariance-not-positive-definite"}


def test_bad_arguments(paper_sim):
    with pytest.raises(InputError, match="unknown method"):
        calibrate(paper_sim[0], "7")
    with pytest.raises(InputError, match="needs at least"):
        calibrate(paper_sim[0].slice(0, 50), "1")
