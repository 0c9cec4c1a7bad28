import gzip

import numpy as np
import pytest

from magcal.errors import InputError
from magcal.recording import Recording, load_recording

HEADER = ("time_s,gyr_x_rad_s,gyr_y_rad_s,gyr_z_rad_s,acc_x_m_s2,acc_y_m_s2,acc_z_m_s2,"
          "mag_x,mag_y,mag_z")


def rows(n=20, dt=0.01):
    return [f"{i * dt:.4f},0.1,0.2,0.3,0,0,9.81,100,200,300" for i in range(n)]


def write(tmp_path, lines, name="rec.csv"):
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


def test_round_trip_gzip_keeps_everything(tmp_path, paper_sim):
    recording = paper_sim[0]
    path = recording.save(tmp_path / "sim.csv.gz")
    assert path.read_bytes()[:2] == b"\x1f\x8b"
    loaded = load_recording(path)
    for name in ("time", "gyr", "acc", "mag", "ref_quat", "ref_euler_deg"):
        np.testing.assert_allclose(getattr(loaded, name), getattr(recording, name), rtol=1e-9)
    assert loaded.meta == recording.meta


def test_unit_variants_are_converted(tmp_path):
    header = HEADER.replace("_rad_s", "_deg_s").replace("_m_s2", "_g")
    lines = [header] + [f"{i * 0.01},180,0,0,0,0,1,1,2,3" for i in range(5)]
    rec = load_recording(write(tmp_path, lines))
    np.testing.assert_allclose(rec.gyr[0], [np.pi, 0, 0])
    np.testing.assert_allclose(rec.acc[0], [0, 0, 9.80665])


def test_extra_columns_kept_and_comments_read(tmp_path):
    lines = ["# unit_id: A7", "# protocol: binary-v1", HEADER + ",temp_c"]
    lines += [r + ",21.5" for r in rows(5)]
    rec = load_recording(write(tmp_path, lines))
    assert rec.meta == {"unit_id": "A7", "protocol": "binary-v1"}
    np.testing.assert_allclose(rec.extra["temp_c"], 21.5)


@pytest.mark.parametrize("mutate, message", [
    (lambda ls: [ls[0].replace(",mag_z", "")] + [r.rsplit(",", 1)[0] for r in ls[1:]],
     "missing column mag_z"),
    (lambda ls: [ls[0].replace("mag_y", "mag_x")] + ls[1:], "column 'mag_x' appears twice"),
    (lambda ls: ls[:5] + [ls[5].replace(",200,", ",abc,")] + ls[6:], "line 6, column 9: 'abc'"),
    (lambda ls: ls[:5] + [ls[5].replace(",200,", ",nan,")] + ls[6:], "line 6: magnetometer"),
    (lambda ls: ls[:5] + [ls[5].replace(",0.2,", ",inf,")] + ls[6:], "line 6: gyroscope"),
    (lambda ls: ls[:5] + [ls[3]] + ls[6:], "line 6: time_s is not strictly increasing"),
    (lambda ls: ls[:5] + [ls[5] + ",7"] + ls[6:], "line 6: 11 fields"),
    (lambda ls: ls[:1], "no samples"),
    (lambda ls: [], "no header"),
])
def test_contract_violations_are_named(tmp_path, mutate, message):
    path = write(tmp_path, mutate([HEADER] + rows()))
    with pytest.raises(InputError, match=message.replace("(", r"\(")):
        load_recording(path)


def test_irregular_sampling_and_gaps_are_refused(tmp_path):
    jitter = [HEADER] + [f"{t:.4f},0,0,0,0,0,9.8,1,2,3"
                         for t in np.cumsum(np.random.default_rng(0).uniform(0.005, 0.02, 50))]
    with pytest.raises(InputError, match="sampling is irregular"):
        load_recording(write(tmp_path, jitter))
    gap = [HEADER] + rows(10) + [r.replace("0.0", "5.0", 1) for r in rows(10)[1:]]
    with pytest.raises(InputError, match="gap"):
        load_recording(write(tmp_path, gap, "gap.csv"))


def test_a_few_dropped_samples_are_accepted(tmp_path):
    lines = [HEADER] + rows(100)
    del lines[40], lines[70]
    assert len(load_recording(write(tmp_path, lines))) == 98


def test_unreadable_files(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        load_recording(tmp_path / "nope.csv")
    bad = tmp_path / "bad.csv.gz"
    bad.write_bytes(b"not gzip at all")
    with pytest.raises(InputError, match="not a readable CSV"):
        load_recording(bad)
    binary = tmp_path / "bin.csv"
    binary.write_bytes(gzip.compress(b"x" * 100))
    with pytest.raises(InputError):
        load_recording(binary)


def test_require_samples_message():
    rec = Recording(np.arange(10) * 0.01, np.zeros((10, 3)), np.zeros((10, 3)), np.ones((10, 3)))
    with pytest.raises(InputError, match="10 samples but calibration needs at least 200"):
        rec.require_samples(200, "calibration")


def test_real_recordings_load(data_dir):
    for path in sorted(data_dir.glob("*.csv.gz")):
        rec = load_recording(path)
        assert len(rec) > 1000 and rec.has_reference == ("calibration" not in path.name)
