"""Posture estimators: frames, known rotations, round trips, the posture command."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from magcal.calibration import calibrate
from magcal.calibration.model import Calibration
from magcal.cli import main
from magcal.errors import InputError
from magcal.geometry import euler_deg, rotation_from_euler_deg, rotation_from_wxyz, wxyz
from magcal.posture import (
    POSTURE_COLUMNS,
    cumulative_product,
    fuse_vqf,
    integrate_gyro,
    levelled_start,
    reference_quaternions,
    rejection_settings,
)
from magcal.recording import Recording, load_recording
from magcal.sensors import G0
from magcal.simulate import SimulationConfig, simulate
from magcal.validation import (
    error_angles,
    heading_offset,
    moving_mask,
    remove_heading_offset,
    score,
)

DIP = np.radians(50)
FIELD_ENU = np.array([0.0, np.cos(DIP), -np.sin(DIP)])  # north and down


def angle_deg(q_a, q_b):
    return np.degrees((rotation_from_wxyz(q_a) * rotation_from_wxyz(q_b).inv()).magnitude())


def static_recording(rotation: Rotation, seconds=30.0, rate=100.0) -> Recording:
    """A unit held still at ``rotation`` (body -> world) in a field pointing north and down."""
    n = int(seconds * rate)
    ones = np.ones((n, 1))
    return Recording(np.arange(n) / rate, np.zeros((n, 3)),
                     ones * rotation.inv().apply([0.0, 0.0, G0]),
                     ones * rotation.inv().apply(FIELD_ENU))


@pytest.fixture(scope="module")
def simulated():
    recording, truth = simulate(SimulationConfig(motion="validation", duration_s=30), seed=7)
    return recording, Calibration.from_dict(truth.calibration_dict(), method="truth")


@pytest.mark.parametrize("variant", ["offline", "real-time"])
def test_vqf_9d_matches_the_contract_frames_on_a_known_rotation(variant):
    rotation = rotation_from_euler_deg(np.array([10.0, 20.0, 30.0]))
    estimate = fuse_vqf(static_recording(rotation), variant=variant)
    # VQF's world frame is ENU (heading from the field's horizontal part, y north), body ->
    # world, w first: exactly CONTRACTS.md section 1.
    assert angle_deg(estimate.quat[-1], wxyz(rotation)) < 0.1
    np.testing.assert_allclose(estimate.euler_deg[-1], [10.0, 20.0, 30.0], atol=0.1)
    assert estimate.settings["dimensions"] == "9D"


def test_vqf_6d_gets_roll_and_pitch_but_not_heading():
    rotation = rotation_from_euler_deg(np.array([-25.0, 15.0, 70.0]))
    estimate = fuse_vqf(static_recording(rotation), use_mag=False)
    np.testing.assert_allclose(estimate.euler_deg[-1, :2], [-25.0, 15.0], atol=0.1)
    assert (estimate.settings["dimensions"], estimate.settings["magnetometer"]) == ("6D", "none")


def test_vqf_settings_state_the_magnetic_rejection(simulated):
    recording, calibration = simulated
    estimate = fuse_vqf(recording, calibration, mag_rejection=False)
    assert estimate.settings["params"]["magDistRejectionEnabled"] is False
    assert "rejection off" in estimate.describe() and "calibrated (truth)" in estimate.describe()


def test_calibrated_fusion_follows_the_simulated_motion(simulated):
    recording, calibration = simulated
    estimate = fuse_vqf(recording, calibration)
    errors = angle_deg(estimate.quat, recording.ref_quat)
    assert np.sqrt(np.mean(errors[500:] ** 2)) < 1.0


def test_gyro_integration_of_a_constant_rate_is_exact():
    rate = 100.0
    n = 201
    omega = np.array([0.3, -0.2, np.pi / 2])  # body frame, rad/s
    start = rotation_from_euler_deg(np.array([5.0, -10.0, 40.0]))
    recording = Recording(np.arange(n) / rate, np.tile(omega, (n, 1)), np.zeros((n, 3)),
                          np.zeros((n, 3)))
    estimate = integrate_gyro(recording, start=start)
    times = recording.time[[0, 100, 200]]
    # A body-frame rate composes on the right: R(t) = R0 exp(t [w x]).
    expected = wxyz(start * Rotation.from_rotvec(np.outer(times, omega)))
    assert angle_deg(estimate.quat[[0, 100, 200]], expected).max() < 1e-9


def test_gyro_integration_of_the_simulation_tracks_the_truth(simulated):
    recording, _ = simulated
    errors = angle_deg(integrate_gyro(recording).quat, recording.ref_quat)
    assert errors[0] < 1e-6  # starts at the reference's first sample
    assert errors.max() < 5.0  # then drifts with the simulated gyro bias only


def test_gyro_start_is_the_first_valid_reference_sample(simulated):
    recording, _ = simulated
    partial = recording.slice(0)
    partial.ref_quat = recording.ref_quat.copy()
    partial.ref_quat[:50] = np.nan
    estimate = integrate_gyro(partial)
    assert estimate.settings["start_index"] == 50
    assert angle_deg(estimate.quat[50], recording.ref_quat[50]) < 1e-6


def test_levelled_start_recovers_roll_and_pitch():
    rotation = rotation_from_euler_deg(np.array([12.0, -30.0, 75.0]))
    acc = np.tile(rotation.inv().apply([0.0, 0.0, G0]), (20, 1))
    np.testing.assert_allclose(euler_deg(levelled_start(acc)), [12.0, -30.0, 0.0], atol=1e-9)


@pytest.mark.parametrize("n", [1, 2, 7, 64, 1000])
def test_cumulative_product_equals_the_sequential_product(n):
    steps = Rotation.random(n, random_state=n)
    sequential = [steps[0]]
    for step in steps[1:]:
        sequential.append(sequential[-1] * step)
    error = (cumulative_product(steps) * Rotation.concatenate(sequential).inv()).magnitude()
    assert error.max() < 1e-9


def test_euler_and_quaternion_round_trip(simulated):
    recording, calibration = simulated
    estimate = fuse_vqf(recording, calibration)
    back = wxyz(rotation_from_euler_deg(estimate.euler_deg))
    assert angle_deg(back, estimate.quat).max() < 1e-6


def test_reference_from_euler_columns_equals_the_quaternion_columns(simulated):
    recording, _ = simulated
    from_quat = reference_quaternions(recording)
    euler_only = recording.slice(0)
    euler_only.ref_quat = None
    euler_only.ref_euler_deg[:3] = np.nan
    from_euler = reference_quaternions(euler_only)
    assert np.isnan(from_euler[:3]).all()
    assert angle_deg(from_euler[3:], from_quat[3:]).max() < 1e-6


def test_bad_estimator_options_are_refused(simulated):
    recording, calibration = simulated
    with pytest.raises(InputError, match="variant"):
        fuse_vqf(recording, variant="smoothing")
    with pytest.raises(InputError, match="magnetometer is disabled"):
        fuse_vqf(recording, calibration, use_mag=False)


@pytest.fixture(scope="module")
def recording_file(tmp_path_factory, simulated):
    return simulated[0].save(tmp_path_factory.mktemp("posture") / "walk.csv")


@pytest.mark.parametrize("options", [[], ["--no-mag"], ["--gyro-only"],
                                     ["--no-mag-rejection", "--variant", "real-time"]])
def test_posture_command_writes_one_row_per_recording_row(tmp_path, recording_file, options,
                                                          capsys):
    out = tmp_path / "posture.csv"
    assert main(["posture", str(recording_file), "-o", str(out), *options]) == 0
    header, *rows = out.read_text().splitlines()
    assert header.split(",") == list(POSTURE_COLUMNS)
    table = np.loadtxt(rows, delimiter=",")
    recording = load_recording(recording_file)
    assert len(table) == len(recording)
    np.testing.assert_allclose(table[:, 0], recording.time)
    np.testing.assert_allclose(np.linalg.norm(table[:, 1:5], axis=1), 1.0, atol=1e-8)
    assert "wrote" in capsys.readouterr().out


def test_posture_command_refuses_a_profile_with_no_mag(tmp_path, recording_file, capsys):
    profile = tmp_path / "p.json"
    profile.write_text("{}")
    status = main(["posture", str(recording_file), "--profile", str(profile), "--no-mag",
                   "-o", str(tmp_path / "out.csv")])
    assert status == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert not (tmp_path / "out.csv").exists()


# --- Rejection settings from the profile's quality ------------------------------------------

MAGNET_START_S, MAGNET_END_S = 15.0, 23.0


@pytest.fixture(scope="module")
def good_profile_case(paper_sim):
    """A profile calibrated (ellipsoid) on the paper-like calibration motion, and a validation
    motion of the same unit with its true calibration (to place a magnet in raw units)."""
    calibration_recording, _, truth = paper_sim
    profile = calibrate(calibration_recording, method="ellipsoid")
    recording, _ = simulate(SimulationConfig(motion="validation", duration_s=45), seed=11)
    return recording, profile, truth


def with_magnet(recording, truth, field_world=(0.6, 0.0, 0.0)):
    """A world-fixed extra field (0.6 of the earth field, east) from 15 to 23 s."""
    t = recording.time
    on = ((t >= MAGNET_START_S) & (t <= MAGNET_END_S)).astype(float)[:, None]
    body = rotation_from_wxyz(recording.ref_quat).inv().apply(field_world) * on
    out = recording.slice(0)
    out.mag = recording.mag + truth.raw_from_body(body) - truth.offset
    return out


def heading_errors_deg(estimate, recording, offset_from=None):
    """Heading error per sample after removing the world-frame offset of ``offset_from``
    (default: the estimate's own), so that a magnet's pull is not averaged into the offset."""
    scored = moving_mask(recording)
    reference = (offset_from or estimate).quat[scored]
    offset = heading_offset(reference, recording.ref_quat[scored])
    heading, _ = error_angles(remove_heading_offset(estimate.quat, offset), recording.ref_quat)
    return np.degrees(np.abs(heading)), scored


def quality_of(spread, residual=None, verdict="pass"):
    return Calibration("ellipsoid", np.zeros(3), np.eye(3),
                       quality={"field_norm_spread": spread, "verdict": verdict,
                                "residual_rms": spread if residual is None else residual})


@pytest.mark.parametrize("calibration", [None, Calibration("truth", np.zeros(3), np.eye(3)),
                                         quality_of(0.04), quality_of(0.01, residual=0.05),
                                         quality_of(0.005, verdict="fail"),
                                         quality_of(float("nan"))])
def test_vqf_defaults_without_a_good_profile(calibration):
    assert rejection_settings(calibration) == ({}, "")


def test_a_good_profile_relaxes_the_dip_test_and_the_first_field_wait():
    settings, reason = rejection_settings(quality_of(0.02))
    # VQF's defaults are 10 deg and 5 s (vqf.hpp); the norm test keeps VQF's 10 %.
    assert settings == {"magDipTh": 20.0, "magNewFirstTime": 2.0}
    assert "good profile" in reason and "2.0 %" in reason


def test_a_good_profile_keeps_the_heading_accurate_with_rejection_on(good_profile_case):
    recording, profile, _ = good_profile_case
    assert rejection_settings(profile)[0]  # the ellipsoid fit of the simulation is good
    errors, scored = heading_errors_deg(fuse_vqf(recording, profile), recording)
    assert np.sqrt(np.mean(errors[scored] ** 2)) <= 1.0


def test_a_good_profile_still_rejects_a_magnet(good_profile_case):
    recording, profile, truth = good_profile_case
    disturbed = with_magnet(recording, truth)
    during = (recording.time >= MAGNET_START_S) & (recording.time <= MAGNET_END_S + 5)
    clean = fuse_vqf(recording, profile)
    rejected, _ = heading_errors_deg(fuse_vqf(disturbed, profile), recording, clean)
    followed, _ = heading_errors_deg(fuse_vqf(disturbed, profile, mag_rejection=False),
                                     recording, clean)
    # A 0.6 field east turns the horizontal field by ~40 deg: without rejection the heading
    # is pulled towards it (VQF's 9 s heading filter); with rejection the gyro carries it.
    assert followed[during].max() > 10.0
    assert rejected[during].max() < 2.0


def test_user_params_override_the_profile_settings(good_profile_case):
    recording, profile, _ = good_profile_case
    estimate = fuse_vqf(recording, profile, params={"magDipTh": 7.0})
    assert estimate.settings["params"]["magDipTh"] == 7.0
    assert "good profile" in estimate.describe()
    plain = fuse_vqf(recording, profile, profile_settings=False)
    assert "magDipTh" not in plain.settings["params"] and "good profile" not in plain.describe()


def test_a_good_profile_recovers_the_running_phone_trial(data_dir):
    """Running with the phone in the hand: VQF's default dip test flags the undisturbed field
    (the real-time inclination error) and the heading drifts on the gyro."""
    folder = data_dir / "phone_more"
    trial = load_recording(folder / "phone_Jakob_iPhone4S_NoDist_RunningHand.csv.gz")
    profile = calibrate(load_recording(folder / "phone_iPhone4S_d3_calibration.csv.gz"),
                        method="ellipsoid")
    scored = moving_mask(trial) & np.isfinite(trial.ref_quat[:, 0])
    rmse = {name: score(name, fuse_vqf(trial, profile, **options), trial.ref_quat,
                        scored).heading_rmse_deg
            for name, options in {"off": {"mag_rejection": False},
                                  "defaults": {"profile_settings": False}, "profile": {}}.items()}
    assert rmse["defaults"] > rmse["off"] + 5.0  # what the defaults cost (13.6 vs 4.3 deg)
    assert rmse["profile"] < rmse["off"] + 1.0
