"""Table 2 validation: BROAD error metrics, heading-offset removal, reports, the command."""

import json
from xml.etree import ElementTree

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from magcal.calibration.model import Calibration
from magcal.cli import main
from magcal.geometry import rotation_from_euler_deg, wxyz
from magcal.profile import build_profile, write_profile
from magcal.simulate import SimulationConfig, simulate
from magcal.validation import (
    GYRO_ONLY,
    RAW_FUSION,
    error_angles,
    fusion_name,
    heading_offset,
    moving_mask,
    print_table2_demo,
    remove_heading_offset,
    validation_table,
)

CONFIG = SimulationConfig(motion="validation", duration_s=30)
SVG = "{http://www.w3.org/2000/svg}"


def quat(roll, pitch, yaw):
    return wxyz(rotation_from_euler_deg(np.array([[roll, pitch, yaw]], dtype=float)))


@pytest.fixture(scope="module")
def simulated():
    recording, truth = simulate(CONFIG, seed=3)
    return recording, Calibration.from_dict(truth.calibration_dict(), method="truth")


@pytest.fixture(scope="module")
def report(simulated):
    recording, calibration = simulated
    return validation_table(recording, {"truth": calibration})


def test_pure_heading_and_pure_inclination_errors():
    reference = quat(20, -10, 45)
    turned = wxyz(Rotation.from_euler("z", 10, degrees=True) * rotation_from_euler_deg(
        np.array([[20.0, -10.0, 45.0]])))
    tilted = wxyz(Rotation.from_euler("x", 5, degrees=True) * rotation_from_euler_deg(
        np.array([[20.0, -10.0, 45.0]])))
    heading, inclination = error_angles(np.vstack([turned, tilted]), np.vstack([reference] * 2))
    np.testing.assert_allclose(np.degrees(heading), [10.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(np.degrees(inclination), [0.0, 5.0], atol=1e-9)


def test_heading_error_is_signed_and_wrapped():
    heading, _ = error_angles(quat(0, 0, -170), quat(0, 0, 170))
    assert np.degrees(heading[0]) == pytest.approx(20.0)


def test_constant_heading_offset_is_found_and_removed():
    rng = np.random.default_rng(0)
    reference = wxyz(rotation_from_euler_deg(rng.uniform([-40, -40, -180], [40, 40, 180],
                                                         (500, 3))))
    noise = Rotation.from_rotvec(rng.normal(0, np.radians(0.5), (500, 3)))
    estimate = wxyz(Rotation.from_euler("z", 40, degrees=True) * noise
                    * Rotation.from_quat(reference[:, [1, 2, 3, 0]]))
    offset = heading_offset(estimate, reference)
    assert np.degrees(offset) == pytest.approx(40.0, abs=0.1)
    heading, inclination = error_angles(remove_heading_offset(estimate, offset), reference)
    assert np.degrees(np.sqrt(np.mean(heading ** 2))) < 1.0
    # The removal turns the world frame about z: the inclination error is untouched.
    np.testing.assert_allclose(inclination, error_angles(estimate, reference)[1], atol=1e-12)


def test_moving_samples_exclude_the_initial_rest(simulated):
    recording, _ = simulated
    mask = moving_mask(recording)
    assert not mask[: int(2.5 * recording.rate_hz)].any()  # 3 s still at the start
    assert mask[int(5 * recording.rate_hz):-int(recording.rate_hz)].all()


def test_table_rows_and_calibration_effect(report):
    names = [row.name for row in report.rows]
    assert names == ["gyro integration only", "fusion, no calibration", "fusion + truth"]
    calibrated, raw = report.row("fusion + truth"), report.row("fusion, no calibration")
    assert calibrated.heading_rmse_deg < 1.0
    assert raw.heading_rmse_deg > 5 * calibrated.heading_rmse_deg
    assert calibrated.inclination_rmse_deg < 1.0
    assert "heading offset" in report.to_text() and "2 atan(|z/w|)" in report.to_text()


def test_euler_reference_gives_the_same_table(simulated, report):
    recording, calibration = simulated
    euler_only = recording.slice(0)
    euler_only.ref_quat = None
    other = validation_table(euler_only, {"truth": calibration})
    assert other.reference == "ref Euler"
    for a, b in zip(report.rows, other.rows, strict=False):
        assert a.heading_rmse_deg == pytest.approx(b.heading_rmse_deg, abs=1e-6)
        assert a.inclination_rmse_deg == pytest.approx(b.inclination_rmse_deg, abs=1e-6)


def test_consistency_numbers_favour_the_calibration(report):
    raw, calibrated = report.consistency
    assert calibrated.field_norm_spread_pct < raw.field_norm_spread_pct / 3
    assert calibrated.dip_mean_deg == pytest.approx(CONFIG.dip_deg, abs=1.0)
    assert calibrated.still_samples > 200


def test_without_reference_only_consistency_is_reported(simulated):
    recording, calibration = simulated
    bare = recording.slice(0)
    bare.ref_quat = bare.ref_euler_deg = None
    report = validation_table(bare, {"truth": calibration})
    assert report.rows == [] and len(report.consistency) == 2
    assert "no reference" in report.to_text()
    assert report.to_dict()["table2"] == []


def test_json_report_is_plain_json_with_settings(report):
    doc = json.loads(report.to_json())
    assert doc["heading_offset_removed"] is True
    row = doc["table2"][2]
    assert row["settings"]["estimator"] == "vqf"
    assert row["settings"]["params"]["magDistRejectionEnabled"] is False


def test_demo_table_adds_the_simulator_truth(simulated, capsys):
    _, calibration = simulated
    report = print_table2_demo({"method 2": calibration}, CONFIG, seed=11)
    assert [r.name for r in report.rows][-2:] == ["fusion + method 2", "fusion + simulator truth"]
    assert "fusion + simulator truth" in capsys.readouterr().out


@pytest.fixture(scope="module")
def files(tmp_path_factory, simulated):
    recording, calibration = simulated
    folder = tmp_path_factory.mktemp("validate")
    profile = write_profile(build_profile(calibration), folder / "truth.json")
    bare = recording.slice(0)
    bare.ref_quat = bare.ref_euler_deg = None
    return recording.save(folder / "rec.csv"), bare.save(folder / "bare.csv"), profile


def test_validate_command_json(files, capsys):
    recording, _, profile = files
    assert main(["validate", str(recording), "--profile", str(profile), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [r["name"] for r in doc["table2"]][-1] == "fusion + truth.json (truth)"


def test_validate_command_without_reference(files, capsys):
    _, bare, profile = files
    assert main(["validate", str(bare), "--profile", str(profile)]) == 0
    assert "consistency" in capsys.readouterr().out


@pytest.mark.parametrize("content", ['{"format": "magcal-profile"}', "not json", None])
def test_validate_command_refuses_a_corrupt_profile(files, tmp_path, capsys, content):
    recording, _, _ = files
    profile = tmp_path / "bad.json"
    if content is not None:
        profile.write_text(content)
    assert main(["validate", str(recording), "--profile", str(profile)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "bad.json" in err


def test_validate_command_plot_writes_the_svg_figure(files, tmp_path, capsys):
    recording, _, profile = files
    out = tmp_path / "figs.svg"
    assert main(["validate", str(recording), "--profile", str(profile), "--plot", str(out)]) == 0
    svg = ElementTree.parse(out).getroot()
    texts = [t.text for t in svg.iter(f"{SVG}text")]
    estimators = [GYRO_ONLY, RAW_FUSION, fusion_name("truth.json (truth)")]
    assert all(name in texts for name in [*estimators, "reference"])
    # one line per estimator and the reference in each of roll, pitch and yaw
    assert len(list(svg.iter(f"{SVG}polyline"))) >= 3 * (len(estimators) + 1)
    assert f"Plot written to {out}." in capsys.readouterr().out


@pytest.mark.parametrize("name", ["figs.png", "figs.pdf", "missing/figs.svg"])
def test_validate_plot_path_is_refused_before_computing(files, tmp_path, capsys, monkeypatch,
                                                        name):
    import magcal.cli.posture as posture_cli
    recording, _, profile = files
    monkeypatch.setattr(posture_cli, "validation_table", lambda *a, **k: pytest.fail("computed"))
    out = tmp_path / name
    assert main(["validate", str(recording), "--profile", str(profile), "--plot", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(out.name) in err
    assert ("SVG" in err) != name.startswith("missing")
    assert not out.exists()
