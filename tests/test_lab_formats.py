"""Lab formats (CONTRACTS.md 6): MT Manager exports and delimited text in, OpenSense out.

The exports are written here in MT Manager's ASCII layout ('//' comment lines, a tab-separated
header, tab-separated rows), independently of the importer, from simulated and real
recordings; the importer must give back the same samples, and the pipeline the same numbers.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from magcal.cli import main
from magcal.formats import read_sto
from magcal.recording import load_recording
from magcal.sensors import G0

WRAP32, WRAP16 = 2 ** 32, 2 ** 16
OLD_HEADER = ["// Start Time: Unknown", "// Update Rate: 100.0Hz",
              "// Filter Profile: human (46.1)", "// Option Flags: AHS Disabled ICC Disabled",
              "// Firmware Version: 4.0.2"]


def new_header(device_id: str, product: str = "MTW2-3A7G6") -> list[str]:
    return ["// General information:", "//  MT Manager version: 2022.0.0",
            "// Device information:", f"//  DeviceId: {device_id}",
            f"//  ProductCode: {product}", "//  Firmware revision: 4.6.0",
            "// Device settings:", "//  Filter profile: general(39.0)",
            "// Update rate: 100.00Hz"]


def write_mt_export(path, recording, *, comments=OLD_HEADER, first_tick=WRAP32 - 250,
                    first_counter=WRAP16 - 6, skip=(), cells=None, quat=None, start=0):
    """An MT Manager ASCII export of ``recording`` (rows ``skip`` left out: dropped packets).

    ``cells`` maps (row, column name) -> text, to plant NaN or empty cells.
    """
    columns = ["PacketCounter", "SampleTimeFine", "Acc_X", "Acc_Y", "Acc_Z", "Gyr_X",
               "Gyr_Y", "Gyr_Z", "Mag_X", "Mag_Y", "Mag_Z"]
    if quat is not None:
        columns += ["Quat_q0", "Quat_q1", "Quat_q2", "Quat_q3"]
    lines = [*comments, "\t".join(columns)]
    for k in range(start, len(recording)):
        if k in skip:
            continue
        tick = (first_tick + round(recording.time[k] * 1e4)) % WRAP32
        values = [str((first_counter + k) % WRAP16), str(tick)]
        values += [f"{v:.10g}" for v in (*recording.acc[k], *recording.gyr[k],
                                         *recording.mag[k])]
        if quat is not None:
            values += [f"{v:.6f}" for v in quat[k]]
        for (row, name), text in (cells or {}).items():
            if row == k:
                values[columns.index(name)] = text
        lines.append("\t".join(values))
    path.write_text("\n".join(lines) + "\n")
    return path


def angle_between(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Rotation angle (rad) between ``w, x, y, z`` orientations, row by row."""
    return (Rotation.from_quat(p[:, [1, 2, 3, 0]]).inv()
            * Rotation.from_quat(q[:, [1, 2, 3, 0]])).magnitude()


def run(capsys, *args):
    status = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return status, out, err


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    """A simulated 40 s calibration motion (100 Hz), saved and loaded back."""
    folder = tmp_path_factory.mktemp("lab")
    assert main(["simulate", str(folder / "sim.csv"), "--duration", "40", "--seed", "3"]) == 0
    return folder, load_recording(folder / "sim.csv")


def profile_numbers(path):
    calibration = json.loads(path.read_text())["calibration"]
    return np.concatenate([np.ravel(calibration[k]) for k in ("offset", "soft_iron",
                                                               "alignment")])


# -- --from xsens ----------------------------------------------------------------------------

def test_xsens_wraps_gaps_and_nan_cells(sim, tmp_path, capsys):
    _, rec = sim
    skipped = {100, 101, 102, 2500}
    planted = {(200, "Mag_X"): "NaN", (300, "Gyr_Z"): "", (400, "SampleTimeFine"): "NaN"}
    export = write_mt_export(tmp_path / "trial-000_00B421AF.txt", rec, skip=skipped,
                             cells=planted)
    status, out, err = run(capsys, "import", export, "--from", "xsens", "-o", tmp_path / "r.csv")
    assert status == 0, err
    imported = load_recording(tmp_path / "r.csv")
    kept = [k for k in range(len(rec)) if k not in skipped and k not in (200, 300, 400)]
    # SampleTimeFine wrapped 32 bits after 3 samples and PacketCounter 16 bits after 6:
    # the time must still be the recording's, from 0, at every kept sample.
    np.testing.assert_allclose(imported.time, rec.time[kept], atol=1e-9)
    np.testing.assert_allclose(imported.mag, rec.mag[kept], rtol=1e-9)
    np.testing.assert_allclose(imported.gyr, rec.gyr[kept], rtol=1e-9, atol=1e-12)
    meta = imported.meta
    assert meta["unit_id"] == "00B421AF"           # from the file name
    assert meta["mag_unit"] == "a.u."
    assert "model" not in meta                     # the old header names no product
    assert meta["dropped_samples"] == "4"          # counter gaps 3 + 1, across the wrap
    assert meta["incomplete_rows_dropped"] == "3"
    assert float(meta["rate_hz"]) == 100.0
    assert "4 dropped" in out and "3 incomplete rows" in out


def test_xsens_header_names_unit_and_model(sim, tmp_path, capsys):
    _, rec = sim
    export = write_mt_export(tmp_path / "export.txt", rec.slice(0, 300),
                             comments=new_header("00B4A2C5"), first_tick=12345,
                             first_counter=7)
    status, _, err = run(capsys, "import", export, "--from", "xsens", "--segment", "pelvis",
                         "-o", tmp_path / "out")
    assert status == 0, err
    meta = load_recording(tmp_path / "out" / "00B4A2C5.csv").meta
    assert (meta["unit_id"], meta["model"], meta["segment"]) == ("00B4A2C5",
                                                                "Xsens MTW2-3A7G6", "pelvis")


def test_xsens_vendor_orientation_kept_as_extra_columns_not_reference(sim, tmp_path, capsys):
    _, rec = sim
    export = write_mt_export(tmp_path / "q.txt", rec.slice(0, 200), quat=rec.ref_quat)
    assert run(capsys, "import", export, "--from", "xsens", "-o", tmp_path / "q.csv")[0] == 0
    imported = load_recording(tmp_path / "q.csv")
    assert not imported.has_reference
    np.testing.assert_allclose(imported.extra["xsens_qw"], rec.ref_quat[:200, 0], atol=1e-6)


@pytest.mark.parametrize("change, missing", [
    (lambda text: text.replace("Mag_", "Field_"),
     "no magnetometer columns (Mag_X/Y/Z): in MT Manager's Export, tick Magnetic Field"),
    (lambda text: text.replace("Mag_Y", "MagY").replace("Mag_Z", "MagZ"), "Mag_Y, Mag_Z"),
    (lambda text: text.replace("SampleTimeFine", "STF").replace("PacketCounter", "PC")
     .replace("// Update Rate: 100.0Hz\n", ""), "no time columns (SampleTimeFine, "
     "PacketCounter) and states no update rate: give --rate HZ"),
])
def test_not_an_mt_manager_export_is_one_line(sim, tmp_path, capsys, change, missing):
    _, rec = sim
    export = write_mt_export(tmp_path / "x.txt", rec.slice(0, 50))
    export.write_text(change(export.read_text()))
    status, _, err = run(capsys, "import", export, "--from", "xsens", "-o", tmp_path / "o.csv")
    assert status == 2
    assert len(err.strip().splitlines()) == 1 and missing in err, err
    assert not (tmp_path / "o.csv").exists()


def test_a_recording_csv_is_not_an_xsens_export(sim, capsys, tmp_path):
    folder, _ = sim
    status, _, err = run(capsys, "import", folder / "sim.csv", "--from", "xsens",
                         "-o", tmp_path / "o.csv")
    assert status == 2 and "not an MT Manager export" in err and "Acc_X" in err


def test_packet_counter_alone_times_by_the_header_rate(sim, tmp_path, capsys):
    _, rec = sim
    export = write_mt_export(tmp_path / "pc.txt", rec.slice(0, 400), skip={50})
    lines = export.read_text().splitlines()
    stripped = [ln if ln.startswith("//") else "\t".join(
        c for i, c in enumerate(ln.split("\t")) if i != 1) for ln in lines]
    export.write_text("\n".join(stripped) + "\n")
    assert run(capsys, "import", export, "--from", "xsens", "-o", tmp_path / "pc.csv")[0] == 0
    imported = load_recording(tmp_path / "pc.csv")
    np.testing.assert_allclose(imported.time, np.delete(rec.time[:400], 50), atol=1e-9)
    assert imported.meta["dropped_samples"] == "1"


def test_mt_export_round_trip_gives_the_same_profile(sim, tmp_path, capsys):
    """simulate -> MT Manager export -> import -> calibrate == calibrate the simulation."""
    folder, rec = sim
    export = write_mt_export(tmp_path / "rt-000_00B42D1C.txt", rec)
    assert run(capsys, "import", export, "--from", "xsens", "-o", tmp_path / "imp.csv")[0] == 0
    for method in ("1", "ellipsoid"):
        direct, via = tmp_path / f"direct{method}.json", tmp_path / f"via{method}.json"
        for recording, profile in ((folder / "sim.csv", direct), (tmp_path / "imp.csv", via)):
            assert run(capsys, "calibrate", recording, "--method", method, "-o", profile)[0] == 0
        np.testing.assert_allclose(profile_numbers(via), profile_numbers(direct),
                                   rtol=1e-6, atol=1e-8)
        assert json.loads(via.read_text())["sensor"]["unit_id"] == "00B42D1C"
        assert json.loads(via.read_text())["sensor"]["mag_unit"] == "a.u."


def test_real_phone_recording_round_trip(data_dir, tmp_path, capsys):
    """A real raw-magnetometer recording through an MT export: same ellipsoid profile."""
    source = data_dir / "phone_iPhone4S_calibration_d2.csv.gz"
    export = write_mt_export(tmp_path / "phone.txt", load_recording(source))
    assert run(capsys, "import", export, "--from", "xsens", "-o", tmp_path / "phone.csv")[0] == 0
    direct, via = tmp_path / "direct.json", tmp_path / "via.json"
    assert run(capsys, "calibrate", source, "--method", "ellipsoid", "-o", direct)[0] == 0
    assert run(capsys, "calibrate", tmp_path / "phone.csv", "--method", "ellipsoid",
               "-o", via)[0] == 0
    np.testing.assert_allclose(profile_numbers(via), profile_numbers(direct), rtol=1e-6,
                               atol=1e-6)


# -- --from columns --------------------------------------------------------------------------

def write_semicolon_export(path, rec, nan_row=None):
    """ms, deg/s, g and uT in a European export: semicolons and decimal commas."""
    lines = ["# exported by some logger", "t_ms;gx;gy;gz;ax;ay;az;mx;my;mz;temp"]
    for k in range(len(rec)):
        values = [1.7e12 + rec.time[k] * 1e3, *np.degrees(rec.gyr[k]), *(rec.acc[k] / G0),
                  *rec.mag[k], 25.0]
        cells = [f"{v:.12g}".replace(".", ",") for v in values]
        if k == nan_row:
            cells[8] = "NaN"
        lines.append(";".join(cells))
    path.write_text("\n".join(lines) + "\n")
    return path


COLUMN_MAP = "time=t_ms:ms,gyr=gx,gy,gz:deg/s,acc=ax,ay,az:g,mag=mx,my,mz:uT"


def test_columns_with_units_and_decimal_comma(sim, tmp_path, capsys):
    _, rec = sim
    rec = rec.slice(0, 500)
    export = write_semicolon_export(tmp_path / "log.csv", rec, nan_row=42)
    status, _, err = run(capsys, "import", export, "--from", "columns", "--map", COLUMN_MAP,
                         "-o", tmp_path / "out.csv")
    assert status == 0, err
    imported = load_recording(tmp_path / "out.csv")
    kept = np.delete(np.arange(500), 42)
    np.testing.assert_allclose(imported.time, rec.time[kept], atol=2e-6)  # epoch ms origin
    np.testing.assert_allclose(imported.gyr, rec.gyr[kept], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(imported.acc, rec.acc[kept], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(imported.mag, rec.mag[kept], rtol=1e-9)
    assert imported.meta["mag_unit"] == "uT" and imported.meta["incomplete_rows_dropped"] == "1"


def test_columns_json_map_file(sim, tmp_path, capsys):
    _, rec = sim
    export = write_semicolon_export(tmp_path / "log.txt", rec.slice(0, 100))
    mapping = tmp_path / "map.json"
    mapping.write_text(json.dumps({
        "time": {"columns": ["t_ms"], "unit": "ms"}, "gyr": "gx,gy,gz:deg/s",
        "acc": {"columns": ["ax", "ay", "az"], "unit": "g"}, "mag": "mx,my,mz:uT",
        "delimiter": "semicolon", "meta": {"unit_id": "LOGGER-7", "segment": "thigh_r"}}))
    status, _, err = run(capsys, "import", export, "--from", "columns", "--map", mapping,
                         "-o", tmp_path / "dir")
    assert status == 0, err
    imported = load_recording(tmp_path / "dir" / "LOGGER-7.csv")
    assert imported.meta["segment"] == "thigh_r"
    np.testing.assert_allclose(imported.gyr, rec.gyr[:100], rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("column_map, message", [
    ("time=t_ms:ms,gyr=gx,gy,gz:deg/s,acc=ax,ay,az:g,mag=mx,my,mz:uT".replace("gz:", "gq:"),
     "'gq' (gyr) is not in the header"),
    ("time=t_ms:ms,gyr=gx,gy,gz,acc=ax,ay,az:g,mag=mx,my,mz", "'gyr' needs a unit"),
    ("time=t_ms:ms,gyr=gx,gy,gz:furlong/s,acc=ax,ay,az:g,mag=mx,my,mz", "unknown gyr unit"),
    ("time=t_ms:ms,gyr=gx,gy:deg/s,acc=ax,ay,az:g,mag=mx,my,mz", "needs 3 column(s)"),
    ("time=t_ms,acc=ax,ay,az:g,mag=mx,my,mz", "no 'gyr' entry"),
])
def test_bad_column_map_is_one_line(sim, tmp_path, capsys, column_map, message):
    _, rec = sim
    export = write_semicolon_export(tmp_path / "log.csv", rec.slice(0, 20))
    status, _, err = run(capsys, "import", export, "--from", "columns", "--map", column_map,
                         "-o", tmp_path / "o.csv")
    assert status == 2 and message in err and len(err.strip().splitlines()) == 1, err


def test_unwritable_output_refused_before_reading(tmp_path, capsys):
    status, _, err = run(capsys, "import", tmp_path / "does-not-exist.txt", "--from", "xsens",
                         "-o", tmp_path / "no" / "such" / "out.csv")
    assert status == 2 and "cannot write" in err and "does-not-exist" not in err
    status, _, err = run(capsys, "import", tmp_path / "a.txt", tmp_path / "b.txt", "--from",
                         "xsens", "-o", tmp_path / "no" / "folder")
    assert status == 2 and "cannot write the output folder" in err
    assert not (tmp_path / "no").exists()


# -- posture --format opensense --------------------------------------------------------------

STO_HEADER = ["DataRate=100.000000", "DataType=Quaternion", "version=3",
              "OpenSimVersion=4.5", "endheader"]


def posture_csv(capsys, tmp_path, recording, *extra):
    out = tmp_path / f"{recording.stem}.posture.csv"
    assert run(capsys, "posture", recording, *extra, "-o", out)[0] == 0
    table = np.loadtxt(out, delimiter=",", skiprows=1)
    return table[:, 0], table[:, 1:5]


def test_one_recording_sto_holds_the_posture_quaternions(sim, tmp_path, capsys):
    folder, rec = sim
    status, out, err = run(capsys, "posture", folder / "sim.csv", "--format", "opensense",
                           "-o", tmp_path / "one.sto")
    assert status == 0, err
    assert "sim_0003_imu" in out and "no '# segment:' line" in out
    text = (tmp_path / "one.sto").read_text().splitlines()
    assert text[:5] == STO_HEADER and text[5] == "time\tsim_0003_imu"
    _, time, columns = read_sto(tmp_path / "one.sto")
    csv_time, csv_quat = posture_csv(capsys, tmp_path, folder / "sim.csv")
    assert len(time) == len(rec)                      # one row per recording row
    np.testing.assert_allclose(time, csv_time, atol=1e-9)
    np.testing.assert_allclose(columns["sim_0003_imu"], csv_quat, atol=2e-9)
    assert np.allclose(np.linalg.norm(columns["sim_0003_imu"], axis=1), 1, atol=1e-8)


@pytest.fixture
def take(tmp_path, capsys):
    """Three units of one MT Manager take; the first file starts 5 packets late."""
    units = {"00B421AF": "pelvis", "00B421E6": "femur_r", "00B42201": "tibia_r"}
    files = []
    for seed, (device, _) in enumerate(units.items()):
        main(["simulate", str(tmp_path / f"u{seed}.csv"), "--duration", "12", "--seed",
              str(seed + 10)])
        rec = load_recording(tmp_path / f"u{seed}.csv")
        files.append(write_mt_export(tmp_path / f"walk-000_{device}.txt", rec,
                                     comments=new_header(device), start=5 if seed == 0 else 0))
    capsys.readouterr()
    return files, units


def test_take_import_then_sto_in_two_commands(take, tmp_path, capsys):
    files, units = take
    segments = [f"--segment={d}={s}" for d, s in units.items()]
    status, _, err = run(capsys, "import", *files, "--from", "xsens", *segments,
                         "-o", tmp_path / "imported")
    assert status == 0, err
    recordings = [tmp_path / "imported" / f"{d}.csv" for d in units]
    status, _, err = run(capsys, "posture", *recordings, "--format", "opensense",
                         "-o", tmp_path / "walk.sto")
    assert status == 0, err

    _, time, columns = read_sto(tmp_path / "walk.sto")
    assert list(columns) == ["pelvis_imu", "femur_r_imu", "tibia_r_imu"]
    # The late unit shares the take's clock: its first sample is 5 packets (0.05 s) after
    # the others', so the common time base starts there and runs to the shortest end.
    assert [load_recording(r).time[0] for r in recordings] == pytest.approx([0.05, 0, 0])
    assert time[0] == pytest.approx(0.05) and time[-1] == pytest.approx(11.99)
    for path, name in zip(recordings, columns, strict=True):
        csv_time, csv_quat = posture_csv(capsys, tmp_path, path)
        rows = np.searchsorted(csv_time, time - 1e-9)
        np.testing.assert_allclose(columns[name], csv_quat[rows], atol=2e-9)


def test_set_without_shared_times_is_interpolated(take, tmp_path, capsys):
    """Units on one clock at other instants: slerp onto the first unit's times."""
    files, _ = take
    assert run(capsys, "import", files[0], "--from", "xsens", "--segment", "pelvis",
               "-o", tmp_path / "a.csv")[0] == 0
    shifted = load_recording(tmp_path / "a.csv")
    shifted.time = shifted.time + 0.004            # the same motion, 4 ms later
    shifted.meta["segment"] = "torso"
    shifted.save(tmp_path / "b.csv")
    assert run(capsys, "posture", tmp_path / "a.csv", tmp_path / "b.csv", "--format",
               "opensense", "-o", tmp_path / "ab.sto")[0] == 0
    _, time, columns = read_sto(tmp_path / "ab.sto")
    assert time[0] == pytest.approx(0.01)          # the first a-sample inside b's span
    # Interpolating b (a, delayed 4 ms) at a's times gives a 4 ms earlier: about a's
    # orientation 4 ms before, far closer than one whole sample step.
    a, b = columns["pelvis_imu"], columns["torso_imu"]
    step = np.median(angle_between(a[:-1], a[1:]))
    lag = np.median(angle_between(a[:-1], b[1:]))         # b(t+0.01) ~ a(t+0.006)
    assert 0.4 * step < lag < 0.8 * step


def test_profiles_pair_by_unit_id_not_order(take, tmp_path, capsys):
    files, units = take
    segments = [f"--segment={d}={s}" for d, s in units.items()]
    assert run(capsys, "import", *files, "--from", "xsens", *segments,
               "-o", tmp_path / "imp")[0] == 0
    recs = [tmp_path / "imp" / f"{d}.csv" for d in units]
    profiles = []
    for rec in recs:
        profiles.append(tmp_path / f"{rec.stem}.json")
        assert run(capsys, "calibrate", rec, "--method", "ellipsoid", "-o", profiles[-1])[0] == 0
    forward = ["--profile=" + str(p) for p in profiles]
    backward = ["--profile=" + str(p) for p in reversed(profiles)]
    for name, options in (("f.sto", forward), ("b.sto", backward)):
        status, _, err = run(capsys, "posture", *recs, *options, "--format", "opensense",
                             "-o", tmp_path / name)
        assert status == 0, err
    assert (tmp_path / "f.sto").read_text() == (tmp_path / "b.sto").read_text()
    # A profile set from `calibrate REC... -o DIR` pairs the same way.
    assert run(capsys, "calibrate", *recs, "--method", "ellipsoid", "-o", tmp_path / "set")[0] == 0
    assert run(capsys, "posture", *recs, "--profile", tmp_path / "set" / "set.json", "--format",
               "opensense", "-o", tmp_path / "s.sto")[0] == 0
    assert (tmp_path / "s.sto").read_text() == (tmp_path / "f.sto").read_text()
    raw = run(capsys, "posture", *recs, "--format", "opensense", "-o", tmp_path / "raw.sto")
    assert raw[0] == 0 and (tmp_path / "raw.sto").read_text() != (tmp_path / "f.sto").read_text()
    status, _, err = run(capsys, "posture", *recs[:2], *forward[:1], *forward[2:],
                         "--format", "opensense", "-o", tmp_path / "bad.sto")
    assert status == 2 and "00B42201" in err and "matches no recording" in err


def test_posture_set_refusals(take, sim, tmp_path, capsys):
    folder, _ = sim
    status, _, err = run(capsys, "posture", folder / "sim.csv", folder / "sim.csv",
                         "-o", tmp_path / "p.csv")
    assert status == 2 and "--format opensense" in err
    status, _, err = run(capsys, "posture", folder / "sim.csv", folder / "sim.csv",
                         "--format", "opensense", "-o", tmp_path / "p.sto")
    assert status == 2 and "sim_0003_imu" in err        # two columns, one name
    status, _, err = run(capsys, "posture", folder / "sim.csv", "--format", "opensense",
                         "-o", tmp_path / "missing" / "p.sto")
    assert status == 2 and not (tmp_path / "missing").exists()


def test_sto_cells_are_scalar_first_sensor_to_world(tmp_path):
    """A known rotation (90 deg about world z) must appear as w, x, y, z = c, 0, 0, s."""
    from magcal.formats import write_sto

    half = math.radians(90) / 2
    quat = np.array([[math.cos(half), 0.0, 0.0, math.sin(half)]] * 3)
    write_sto(tmp_path / "k.sto", np.array([0.0, 0.01, 0.02]), {"pelvis_imu": quat}, 100.0)
    row = (tmp_path / "k.sto").read_text().splitlines()[6].split("\t")
    assert row[0] == "0.000000000"
    assert [float(v) for v in row[1].split(",")] == pytest.approx([0.70710678, 0, 0, 0.70710678])


def test_windows_export_bom_crlf_latin1(sim, tmp_path, capsys):
    """MT Manager on Windows: a byte-order mark, CRLF line ends, Latin-1 comment text."""
    _, rec = sim
    export = write_mt_export(tmp_path / "win.txt", rec.slice(0, 100),
                             comments=[*new_header("00B421AF"), "// Note: 25 \u00b0C"])
    text = export.read_text().replace("\n", "\r\n")
    export.write_bytes(b"\xef\xbb\xbf" + text.encode("utf-8"))
    assert run(capsys, "import", export, "--from", "xsens", "-o", tmp_path / "a.csv")[0] == 0
    export.write_bytes(text.encode("latin-1"))
    assert run(capsys, "import", export, "--from", "xsens", "-o", tmp_path / "b.csv")[0] == 0
    for name in ("a.csv", "b.csv"):
        imported = load_recording(tmp_path / name)
        assert imported.meta["unit_id"] == "00B421AF" and len(imported) == 100
    (tmp_path / "binary.txt").write_bytes(bytes(range(256)) * 4)
    status, _, err = run(capsys, "import", tmp_path / "binary.txt", "--from", "xsens",
                         "-o", tmp_path / "c.csv")
    assert status == 2 and "not a text file" in err
