"""Lower-rate magnetometers (CONTRACTS.md 2, third version): one row per inertial sample, the
field empty on rows without a magnetometer sample, every command accepting such a file."""

from __future__ import annotations

import numpy as np
import pytest

from magcal.device.writer import RecordingWriter
from magcal.errors import InputError
from magcal.recording import load_recording, parse_recording
from magcal.simulate import SimulationConfig, decimate, decimate_field, field_rows, simulate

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
