"""Lower-rate magnetometers (CONTRACTS.md 2, third version): one row per inertial sample, the
field empty on rows without a magnetometer sample, every command accepting such a file."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from magcal.accuracy import direction_error_summary
from magcal.calibration import calibrate
from magcal.calibration.model import Calibration
from magcal.cli import main
from magcal.device.writer import RecordingWriter
from magcal.errors import CalibrationRefused, InputError
from magcal.guidance import assess
from magcal.posture import fuse_vqf, hold_field, integrate_gyro
from magcal.recording import load_recording, parse_recording
from magcal.simulate import SimulationConfig, decimate, decimate_field, field_rows, simulate
from magcal.validation import validation_table

HEADER = ("time_s,gyr_x_rad_s,gyr_y_rad_s,gyr_z_rad_s,acc_x_m_s2,acc_y_m_s2,acc_z_m_s2,"
          "mag_x,mag_y,mag_z")


def rows(n=12, every=4, empty="", dt=0.0025):
    """Rows at 1/dt with a field on every ``every``-th one, ``empty`` in the others' cells."""
    out = []
    for i in range(n):
        field = "100,200,300" if i % every == 0 else ",".join([empty] * 3)
        out.append(f"{i * dt:.4f},0.1,0.2,0.3,0,0,9.81,{field}")
    return out


@pytest.mark.parametrize("empty", ["", "nan", " ", "NaN"])
def test_empty_or_nan_field_cells_are_rows_without_a_field(empty):
    rec = parse_recording("\n".join(["# mag_rate_hz: 100", HEADER, *rows(empty=empty)]))
    assert len(rec) == 12
    np.testing.assert_array_equal(rec.has_field, np.arange(12) % 4 == 0)
    np.testing.assert_allclose(rec.field_mag, [[100, 200, 300]] * 3)
    assert np.isfinite(rec.gyr).all() and rec.mag_rate_hz == 100.0
    assert rec.rate_hz == pytest.approx(400.0)


def test_mag_rate_is_measured_without_its_metadata_line():
    rec = parse_recording("\n".join([HEADER, *rows(n=41)]))
    assert rec.mag_rate_hz == pytest.approx(100.0)
    full = parse_recording("\n".join([HEADER, *rows(n=41, every=1)]))
    assert full.has_field.all() and full.mag_rate_hz == pytest.approx(400.0)


@pytest.mark.parametrize("field, missing", [("100,,300", 1), (",,300", 2), ("nan,200,nan", 2)])
def test_a_row_with_one_or_two_field_cells_missing_is_refused_naming_it(field, missing):
    lines = [HEADER, *rows()]
    lines[6] = lines[6].rsplit(",", 3)[0] + "," + field  # data row 6 = line 7
    with pytest.raises(InputError, match="line 7: magnetometer value is empty or not finite"):
        parse_recording("\n".join(lines), "rec.csv")


def test_an_empty_inertial_cell_is_still_refused():
    lines = [HEADER, *rows()]
    lines[3] = lines[3].replace(",0.2,", ",,")
    with pytest.raises(InputError, match="line 4: gyroscope value is empty"):
        parse_recording("\n".join(lines))


def test_a_file_without_any_field_sample_is_refused():
    lines = [HEADER] + [r.rsplit(",", 3)[0] + ",,," for r in rows()]
    with pytest.raises(InputError, match="no magnetometer sample"):
        parse_recording("\n".join(lines), "rec.csv")


def test_save_writes_empty_cells_and_round_trips(tmp_path):
    rec, _ = simulate(SimulationConfig(duration_s=4, rate_hz=400, mag_rate_hz=100), seed=3)
    text = rec.to_csv_text()
    assert "# mag_rate_hz: 100\n" in text and "nan" not in text.split("ref_qz\n")[1][:4000]
    data = text.splitlines()[len(rec.meta) + 1:]
    assert data[1].split(",")[7:10] == ["", "", ""] and data[0].split(",")[7] != ""
    loaded = load_recording(rec.save(tmp_path / "low.csv.gz"))
    np.testing.assert_array_equal(loaded.has_field, rec.has_field)
    np.testing.assert_allclose(loaded.field_mag, rec.field_mag)
    np.testing.assert_allclose(loaded.ref_quat, rec.ref_quat, atol=1e-9)
    assert loaded.mag_rate_hz == 100.0


def test_a_lower_rate_without_the_metadata_line_gets_it_when_saved():
    rec, _ = simulate(SimulationConfig(duration_s=2, rate_hz=200, mag_rate_hz=50), seed=0)
    del rec.meta["mag_rate_hz"]
    assert "# mag_rate_hz: 50\n" in rec.to_csv_text()


def test_streaming_writer_leaves_missing_field_empty(tmp_path):
    rec, _ = simulate(SimulationConfig(duration_s=1, rate_hz=400, mag_rate_hz=100), seed=0)
    writer = RecordingWriter(tmp_path / "live.csv", {"mag_rate_hz": 100})
    writer.write(np.column_stack([rec.time, rec.gyr, rec.acc, rec.mag]))
    writer.close({}, "stopped")
    text = (tmp_path / "live.csv").read_text()
    assert "nan" not in text and ",,\n" in text
    loaded = load_recording(tmp_path / "live.csv")
    np.testing.assert_array_equal(loaded.has_field, rec.has_field)
    assert loaded.mag_rate_hz == 100.0


@pytest.mark.parametrize("rate, mag_rate", [(400, 100), (204.8, 102.4), (100, 60), (100, 20)])
def test_field_rows_follow_the_field_rate(rate, mag_rate):
    t = np.arange(int(5 * rate)) / rate
    has = field_rows(t, mag_rate)
    assert has[0] and abs(int(has.sum()) - 5 * mag_rate) <= 1
    gaps = np.diff(t[has])
    assert gaps.max() < 1 / mag_rate + 1 / rate  # never more than one inertial row late


def test_slicing_and_decimation_keep_the_missing_field():
    rec, _ = simulate(SimulationConfig(duration_s=4, rate_hz=400, mag_rate_hz=100), seed=0)
    part = rec.slice(1, 401)
    np.testing.assert_array_equal(part.has_field, rec.has_field[1:401])
    assert part.mag_rate_hz == 100.0
    halved = decimate(rec, 2)  # 200 Hz rows, the field on every other
    assert halved.rate_hz == pytest.approx(200) and halved.mag_rate_hz == pytest.approx(100)
    assert halved.has_field.sum() == rec.has_field.sum()
    slower = decimate_field(rec, 5)
    assert len(slower) == len(rec) and slower.mag_rate_hz == pytest.approx(20)
    np.testing.assert_allclose(slower.field_mag, rec.field_mag[::5])
    full = decimate_field(simulate(SimulationConfig(duration_s=2), seed=0)[0], 4)
    assert full.mag_rate_hz == pytest.approx(25)


# -- every method, posture, validation, the command line ------------------------------------

#: Direction error (deg, median) a lower-rate field may add to the same motion's (the
#: benchmark measures ~0.01 at 400/100 Hz; this allows the spread of one short recording).
CLOSE_DEG = {"ellipsoid": 0.02, "1": 0.05, "2": 0.03, "refined": 0.03}


@pytest.fixture(scope="module")
def same_motion():
    """One 200 Hz motion: all at 50 Hz, and 200 Hz with the same field samples at 50 Hz."""
    recording, truth = simulate(replace(SimulationConfig(), duration_s=40, rate_hz=200), 5)
    truth_cal = Calibration("truth", truth.offset, truth.soft_iron, truth.alignment)
    return decimate(recording, 4), decimate_field(recording, 4), truth_cal


@pytest.mark.parametrize("method", ["ellipsoid", "1", "2", "refined"])
def test_each_method_on_a_lower_rate_field_is_close_to_the_full_rate_result(same_motion,
                                                                            method):
    full, low, truth = same_motion
    results = [calibrate(r, method) for r in (full, low)]
    errors = [direction_error_summary(r, truth)["median_deg"] for r in results]
    assert abs(errors[1] - errors[0]) < CLOSE_DEG[method], errors
    quality = results[1].quality
    assert quality["samples"] == len(low) and quality["rate_hz"] == pytest.approx(200)
    assert quality["field_samples"] == low.has_field.sum() and quality["mag_rate_hz"] == 50
    assert np.isfinite([quality["residual_rms"], quality["field_norm_spread"]]).all()
    assert quality["gaps_percent"] == pytest.approx(results[0].quality["gaps_percent"], abs=3)
    assert quality["verdict"] in ("pass", "warn")


def test_the_filters_update_only_where_there_is_a_field(same_motion):
    _, low, _ = same_motion
    result = calibrate(low, "2")
    n_field = int(low.has_field.sum())
    assert result.diagnostics["gated"] < 0.01 * n_field
    # innovations are those of the field samples: about the magnetometer noise, not NaN
    assert np.all(np.asarray(result.diagnostics["innovation_rms"]) < 3.0)
    assert 1.0 < result.diagnostics["nis_mean"] < 8.0
    assert result.diagnostics["converged"]


def test_rows_before_the_first_field_sample_are_propagated_through(same_motion):
    _, low, truth = same_motion
    late = low.slice(0)
    late.mag = low.mag.copy()
    late.mag[:3] = np.nan  # the first field sample now on row 4
    assert not late.has_field[0]
    for method in ("1", "refined"):
        error = direction_error_summary(calibrate(late, method), truth)["median_deg"]
        assert error < (1.5 if method == "1" else 0.1)


def test_too_few_field_samples_are_refused_naming_the_cause():
    recording, _ = simulate(SimulationConfig(duration_s=10, rate_hz=100, mag_rate_hz=4), 0)
    with pytest.raises(CalibrationRefused, match="only 40 magnetometer samples") as refused:
        calibrate(recording, "1")
    assert refused.value.cause == "few-field-samples"


def test_posture_uses_every_row_and_matches_the_full_field():
    full, truth = simulate(SimulationConfig(motion="validation", duration_s=30, rate_hz=200), 7)
    low = decimate_field(full, 4)
    cal = Calibration.from_dict(truth.calibration_dict(), method="truth")
    for variant in ("offline", "real-time"):
        estimates = [fuse_vqf(r, cal, mag_rejection=False, variant=variant) for r in (full, low)]
        assert len(estimates[1].quat) == len(low) and np.isfinite(estimates[1].quat).all()
        angle = (estimates[0].rotation.inv() * estimates[1].rotation).magnitude()
        assert np.degrees(np.median(angle)) < 0.1
    assert "field at 50 Hz held" in estimates[1].settings["magnetometer"]
    assert np.isfinite(fuse_vqf(low).quat).all()  # raw readings held as they are
    assert np.isfinite(integrate_gyro(low).quat).all()


def test_held_field_is_the_last_sample_turned_by_the_gyro():
    full, truth = simulate(SimulationConfig(duration_s=20, rate_hz=400, mag_noise_rel=0.0,
                                            mag_quantise=False, gyro_noise=0.0,
                                            gyro_bias_deg_s=(0, 0, 0), gyro_lsb_per_deg_s=None),
                           3)
    low = decimate_field(full, 8)
    cal = Calibration.from_dict(truth.calibration_dict(), method="truth")
    held = hold_field(low, cal.apply(low.mag))
    np.testing.assert_array_equal(held[low.has_field], cal.apply(low.field_mag))
    error = np.degrees(np.arccos(np.clip(np.sum(
        held * cal.apply(full.mag), axis=1) / np.linalg.norm(held, axis=1), -1, 1)))
    stale = hold_field(low, cal.apply(low.mag), turn=False)
    stale_error = np.degrees(np.arccos(np.clip(np.sum(
        stale * cal.apply(full.mag), axis=1) / np.linalg.norm(stale, axis=1), -1, 1)))
    assert np.max(error) < 0.2 < np.max(stale_error)  # the gyro turns it; holding does not


def test_validation_numbers_use_the_rows_with_a_field():
    full, truth = simulate(SimulationConfig(motion="validation", duration_s=30, rate_hz=200), 7)
    low = decimate_field(full, 4)
    cal = Calibration.from_dict(truth.calibration_dict(), method="truth")
    reports = [validation_table(r, {"truth": cal}) for r in (full, low)]
    for a, b in zip(reports[0].consistency, reports[1].consistency, strict=True):
        assert b.field_norm_spread_pct == pytest.approx(a.field_norm_spread_pct, rel=0.1)
        assert b.dip_mean_deg == pytest.approx(a.dip_mean_deg, abs=0.1)
        assert 0 < b.still_samples <= a.still_samples / 4 + 1
    truth_rows = [r.row("fusion + truth") for r in reports]
    assert truth_rows[1].heading_rmse_deg == pytest.approx(truth_rows[0].heading_rmse_deg,
                                                           abs=0.05)


def test_guidance_coverage_counts_the_field_samples():
    recording, truth = simulate(SimulationConfig(duration_s=30, rate_hz=400, mag_rate_hz=100), 1)
    cal = Calibration.from_dict(truth.calibration_dict(), method="truth")
    guidance = assess(recording, "forearm", cal)
    assert guidance.coverage.sum() == recording.has_field.sum()
    assert guidance.can_calibrate and guidance.covered_percent > 50
    early = assess(recording.slice(0, 300), "forearm", cal)  # 75 field samples so far
    assert early.coverage.sum() == 75


def test_the_command_line_end_to_end_on_a_lower_rate_file(tmp_path, capsys):
    rec, truth_json = tmp_path / "low.csv", tmp_path / "truth.json"
    assert main(["simulate", str(rec), "--truth", str(truth_json), "--rate", "400",
                 "--mag-rate", "100", "--duration", "40", "--seed", "2"]) == 0
    assert "field at 100 Hz" in capsys.readouterr().out
    loaded = load_recording(rec)
    assert loaded.mag_rate_hz == 100 and loaded.has_field.sum() == len(loaded) // 4
    profile = tmp_path / "p.json"
    assert main(["calibrate", str(rec), "--method", "2", "-o", str(profile)]) == 0
    assert main(["apply", str(profile), str(rec), "-o", str(tmp_path / "body.csv")]) == 0
    body = np.genfromtxt(tmp_path / "body.csv", delimiter=",", skip_header=1)
    assert len(body) == len(loaded)  # one output row per recording row
    np.testing.assert_array_equal(np.isfinite(body[:, 1:]).all(axis=1), loaded.has_field)
    assert np.isnan(body[~loaded.has_field, 1:]).all()
    np.testing.assert_allclose(np.linalg.norm(body[loaded.has_field, 1:], axis=1), 1, atol=0.03)
    assert main(["posture", str(rec), "--profile", str(profile), "-o",
                 str(tmp_path / "posture.csv")]) == 0
    posture = np.genfromtxt(tmp_path / "posture.csv", delimiter=",", skip_header=1)
    assert len(posture) == len(loaded) and np.isfinite(posture).all()
    capsys.readouterr()
    assert main(["validate", str(rec), "--profile", str(profile), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["samples"] == len(loaded)
    assert all(np.isfinite(c["field_norm_spread_pct"]) for c in report["consistency"])
    fusion = [r for r in report["table2"] if r["name"].startswith("fusion +")]
    assert fusion and fusion[0]["heading_rmse_deg"] < 1.0


def test_the_command_line_refuses_a_partial_field_row_in_one_line(tmp_path, capsys):
    lines = [HEADER, *rows(n=300)]
    lines[9] = lines[9].rsplit(",", 3)[0] + ",1,2,"
    (tmp_path / "bad.csv").write_text("\n".join(lines) + "\n")
    assert main(["calibrate", str(tmp_path / "bad.csv"), "--method", "1", "-o",
                 str(tmp_path / "p.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "line 10: magnetometer" in err[0]
    assert not (tmp_path / "p.json").exists()


@pytest.mark.parametrize("method", ["2", "refined"])
def test_a_field_rate_that_does_not_divide_the_inertial_rate(method):
    """60 Hz field under 100 Hz rows (intervals of one and two rows): the same motion and
    noise as the full-rate recording, 40 % of its field samples left out."""
    config = SimulationConfig(duration_s=40, rate_hz=100)
    full, truth = simulate(config, 4)
    low, _ = simulate(replace(config, mag_rate_hz=60), 4)
    assert low.has_field.sum() == pytest.approx(0.6 * len(low), abs=2)
    np.testing.assert_array_equal(low.field_mag, full.mag[low.has_field])
    truth_cal = Calibration("truth", truth.offset, truth.soft_iron, truth.alignment)
    errors = [direction_error_summary(calibrate(r, method), truth_cal)["median_deg"]
              for r in (full, low)]
    assert errors[1] < errors[0] + 0.02 and errors[1] < 0.06, errors


def test_perturbations_keep_a_lower_rate_field():
    from magcal.simulate import add_disturbance, add_still

    recording, _ = simulate(SimulationConfig(duration_s=20, rate_hz=200, mag_rate_hz=50), 0)
    still = add_still(recording, 5.0)
    assert len(still) == len(recording) + 1000
    assert still.has_field[:1000].sum() == pytest.approx(250, abs=1)
    assert np.isfinite(still.field_mag).all() and still.mag_rate_hz == 50
    np.testing.assert_allclose(still.field_mag[:250].mean(axis=0), recording.field_mag[0],
                               atol=1.0)
    disturbed = add_disturbance(recording, 5.0)
    np.testing.assert_array_equal(disturbed.has_field, recording.has_field)
    assert np.abs(disturbed.field_mag - recording.field_mag).max() > 20  # 0.5 field, 2 s
