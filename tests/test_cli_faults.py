"""Issue 19's command-line faults (2, 6, 9, 11), each reproduced as the issue found it."""

from __future__ import annotations

import io
import json
import re
import subprocess
import sys
from xml.etree import ElementTree

import numpy as np
import pytest

from magcal.formats import read_sto
from magcal.recording import load_recording
from magcal.svgplot import LEFT, WIDTH, text_width, validation_svg
from magcal.validation import GYRO_ONLY, RAW_FUSION, ValidationReport, ValidationRow
from tests.test_device_cli import MAGCAL, emulate
from tests.test_lab_formats import profile_numbers, run

SVG = "{http://www.w3.org/2000/svg}"
UNITS = {"00B421AF": "pelvis", "00B421E6": "left thigh", "00B42201": "Right Shank"}


@pytest.fixture(scope="module")
def unit_set(tmp_path_factory):
    """Three units' calibration recordings (20 s each), their segments in the set window's
    words, and the profile set calibrated from them."""
    from magcal.cli import main

    folder = tmp_path_factory.mktemp("units")
    paths = []
    for seed, (unit, segment) in enumerate(UNITS.items()):
        path = folder / f"{unit}.csv"
        assert main(["simulate", str(path), "--duration", "20", "--seed", str(seed)]) == 0
        rec = load_recording(path)
        rec.meta.update(unit_id=unit, segment=segment)
        rec.save(path)
        paths.append(path)
    assert main(["calibrate", *map(str, paths), "--method", "ellipsoid", "-o",
                 str(folder / "profiles")]) == 0
    return folder, paths


# -- fault 2: segment names in the operator's words; a trial using some of the set's units ---

def test_free_text_segments_become_opensense_columns(unit_set, tmp_path, capsys):
    folder, paths = unit_set
    status, _, err = run(capsys, "posture", *paths, "--profile", folder / "profiles" / "set.json",
                         "--format", "opensense", "-o", tmp_path / "all.sto")
    assert status == 0, err                            # was: exit 2, 'left thigh_imu'
    assert list(read_sto(tmp_path / "all.sto")[2]) == ["pelvis_imu", "femur_l_imu",
                                                       "tibia_r_imu"]


def test_a_trial_pairs_with_a_larger_set_by_unit_id(unit_set, tmp_path, capsys):
    folder, paths = unit_set
    trial = [paths[2], paths[0]]                       # two of the three units, out of order
    status, _, err = run(capsys, "posture", *trial, "--profile", folder / "profiles" / "set.json",
                         "--format", "opensense", "-o", tmp_path / "set.sto")
    assert status == 0, err                            # was: "3 profiles for 2 recordings"
    profiles = [folder / "profiles" / f"{p.stem}.json" for p in trial]
    assert run(capsys, "posture", *trial, *(f"--profile={p}" for p in profiles), "--format",
               "opensense", "-o", tmp_path / "one_by_one.sto")[0] == 0
    assert (tmp_path / "set.sto").read_text() == (tmp_path / "one_by_one.sto").read_text()


def test_a_recording_whose_unit_the_set_lacks_is_refused(unit_set, tmp_path, capsys):
    folder, paths = unit_set
    stranger = load_recording(paths[1])
    stranger.meta["unit_id"] = "00B4FFFF"
    stranger.save(tmp_path / "stranger.csv")
    status, _, err = run(capsys, "posture", paths[0], tmp_path / "stranger.csv", "--profile",
                         folder / "profiles" / "set.json", "--format", "opensense",
                         "-o", tmp_path / "x.sto")
    assert status == 2 and "00B4FFFF" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x.sto").exists()


def test_a_refused_unit_of_the_set_matters_only_to_its_recording(unit_set, tmp_path, capsys):
    folder, paths = unit_set
    doc = json.loads((folder / "profiles" / "set.json").read_text())
    doc["profiles"][1].update(profile=None, verdict="fail", refused="too little rotation")
    refused_set = folder / "profiles" / "refused-set.json"
    refused_set.write_text(json.dumps(doc))
    status, _, err = run(capsys, "posture", paths[0], paths[2], "--profile", refused_set,
                         "--format", "opensense", "-o", tmp_path / "ok.sto")
    assert status == 0, err
    status, _, err = run(capsys, "posture", paths[0], paths[1], "--profile", refused_set,
                         "--format", "opensense", "-o", tmp_path / "no.sto")
    assert status == 2 and "unit 00B421E6 was refused (too little rotation)" in err
    assert not (tmp_path / "no.sto").exists()


# -- fault 9: the command line as the README promises it -------------------------------------

def test_method_takes_the_profile_names(unit_set, tmp_path, capsys):
    _, paths = unit_set
    for method in ("2", "kondo-2", "method 2"):
        status, _, err = run(capsys, "calibrate", paths[0], "--method", method,
                             "-o", tmp_path / f"{method}.json")
        assert status == 0, err                        # was: invalid choice 'kondo-2'
    np.testing.assert_array_equal(profile_numbers(tmp_path / "kondo-2.json"),
                                  profile_numbers(tmp_path / "2.json"))
    assert json.loads((tmp_path / "method 2.json").read_text())["method"] == "kondo-2"


def test_an_unknown_method_is_one_line(unit_set, tmp_path, capsys):
    _, paths = unit_set
    from magcal.cli import main

    with pytest.raises(SystemExit) as usage:            # argparse's error, as a user meets it
        main(["calibrate", str(paths[0]), "--method", "3", "-o", str(tmp_path / "p.json")])
    out, err = capsys.readouterr()
    assert usage.value.code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1, err     # was: six usage lines
    assert "unknown method '3'" in err and "kondo-2" in err and "--help" in err


def test_validate_takes_a_set_for_the_recordings_unit(unit_set, tmp_path, capsys):
    folder, paths = unit_set
    trial = tmp_path / "trial.csv"
    from magcal.cli import main

    assert main(["simulate", str(trial), "--duration", "15", "--seed", "1", "--motion",
                 "validation"]) == 0
    rec = load_recording(trial)
    rec.meta["unit_id"] = "00B421E6"
    rec.save(trial)
    capsys.readouterr()
    status, out, err = run(capsys, "validate", trial, "--profile", folder / "profiles" / "set.json")
    assert status == 0, err                            # was: "not a valid magcal profile"
    assert "fusion + 00B421E6.json (ellipsoid, unit 00B421E6 of set.json)" in out
    rec.meta["unit_id"] = "00B4FFFF"
    rec.save(trial)
    status, _, err = run(capsys, "validate", trial, "--profile", folder / "profiles" / "set.json")
    assert status == 2 and len(err.strip().splitlines()) == 1
    assert "is a profile set" in err and "names unit 00B4FFFF" in err and "--profile" in err


def test_import_segment_that_is_a_unit_id_is_refused(tmp_path, capsys):
    from magcal.cli import main
    from tests.test_lab_formats import new_header, write_mt_export

    main(["simulate", str(tmp_path / "s.csv"), "--duration", "5"])
    export = write_mt_export(tmp_path / "walk-000_00B421AF.txt", load_recording(tmp_path / "s.csv"),
                             comments=new_header("00B421AF"))
    capsys.readouterr()
    status, _, err = run(capsys, "import", export, "--from", "xsens", "--segment", "00B421AF",
                         "-o", tmp_path / "r.csv")
    assert status == 2 and "00B421AF=SEGMENT" in err    # was: segment named "00B421AF"
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "r.csv").exists()


@pytest.mark.parametrize("option", [["--segment", "pelvis"], ["--unit-id", "IMU-1"]])
def test_one_segment_or_unit_id_for_several_recordings_is_refused(unit_set, tmp_path, capsys,
                                                                   option):
    _, paths = unit_set
    status, _, err = run(capsys, "calibrate", *paths[:2], "--method", "ellipsoid", *option,
                         "-o", tmp_path / "set")
    assert status == 2 and option[0] in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "set").exists()             # was: both units made pelvis


def test_two_recordings_of_one_unit_id_are_warned_about(unit_set, tmp_path, capsys):
    _, paths = unit_set
    twin = load_recording(paths[1])
    twin.meta["unit_id"] = "00B421AF"                  # a copy-paste slip in the metadata
    twin.save(tmp_path / "twin.csv")
    status, _, err = run(capsys, "calibrate", paths[0], tmp_path / "twin.csv", "--method",
                         "ellipsoid", "-o", tmp_path / "set")
    assert status == 0, err
    assert "warning: 2 recordings name unit 00B421AF" in err
    status, _, err = run(capsys, "posture", paths[0], tmp_path / "twin.csv", "--profile",
                         tmp_path / "set" / "set.json", "--format", "opensense",
                         "-o", tmp_path / "t.sto")
    assert "warning: 2 recordings name unit 00B421AF" in err


def test_demo_table2_holds_every_method_it_compares(capsys):
    from magcal.cli import main

    assert main(["demo"]) == 0
    out = capsys.readouterr().out
    table2 = out[out.index("Table 2 analogue"):]
    for label in ("method 1", "method 2", "ellipsoid", "refined", "simulator truth"):
        assert f"fusion + {label}" in table2, label     # was: refined and ellipsoid missing
    assert "recommended:" in out


def test_record_writes_plain_progress_lines_into_a_log(tmp_path):
    """stderr into a file or pipe (a log): no carriage returns."""
    link = tmp_path / "unit"
    unit = emulate(link, "--rate", "100", "--seconds", "30")
    done = subprocess.run([*MAGCAL, "record", "--port", str(link), "--protocol", "binary-v1",
                           "--seconds", "2", "-o", str(tmp_path / "r.csv")],
                          capture_output=True, timeout=60)  # bytes: text mode hides a \r
    unit.terminate()
    unit.wait(10)
    log = done.stderr.decode()
    assert done.returncode == 0, log
    assert "\r" not in log                             # was: \r progress in the log
    assert re.search(r"^\s+\d+\.\d s\s+\d+ samples", log, re.M), log


def test_record_progress_on_a_terminal_is_rewritten_in_place(monkeypatch):
    from magcal.cli import device

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    for stream, expected in ((Terminal(), "\rfirst\rsecond\n"), (io.StringIO(), "first\n")):
        monkeypatch.setattr(sys, "stderr", stream)
        progress = device._Progress()
        progress.show("first")
        progress.show("second")                        # within 10 s: not logged again
        progress.end()
        assert stream.getvalue() == expected


# -- fault 6: the validate --plot SVG ----------------------------------------------------------

def report_with(names: list[str], errors: dict[str, float]) -> ValidationReport:
    """A validation report with a known reference and, per estimator, a known heading error
    (a sine of the given amplitude, degrees)."""
    time = np.arange(0, 20, 0.01)
    reference = np.column_stack([20 * np.sin(time), 10 * np.cos(time), 60 * np.sin(time / 3)])
    rows = []
    for name in names:
        euler = reference.copy()
        euler[:, 2] += errors[name] * np.sin(time * 1.7)
        rows.append(ValidationRow(name, {}, errors[name], 0.1, 0.0, euler))
    return ValidationReport("trial.csv", len(time), len(time), "ref_q*", rows, [], [], time,
                            reference)


def legend_texts(svg) -> list[tuple[float, str]]:
    """(x, full text) of the legend entries: the texts above the first panel's title."""
    texts = list(svg.iter(f"{SVG}text"))
    first_panel = next(float(t.get("y")) for t in texts if (t.text or "").startswith("roll"))
    return [(float(t.get("x")), "".join(t.itertext())) for t in texts[1:]
            if float(t.get("y")) < first_panel - 20]


@pytest.mark.parametrize("profiles", [1, 4, 9])
def test_the_legend_fits_the_view_box_for_any_number_of_profiles(profiles):
    names = [GYRO_ONLY, RAW_FUSION] + [f"fusion + session-{k:02d}-left-forearm.json "
                                       f"(kondo-{1 + k % 2})" for k in range(profiles)]
    report = report_with(names, {n: 0.5 for n in names})
    svg = ElementTree.fromstring(validation_svg(report))
    entries = legend_texts(svg)
    assert sorted(text for _, text in entries) == sorted([*names, "reference"])
    view_width = float(svg.get("viewBox").split()[2])
    for x, text in entries:                            # was: 4 profiles ran off at x > 1000
        assert LEFT <= x and x + text_width(text) <= view_width == WIDTH, text


def heading_error_ticks(svg) -> list[float]:
    texts = list(svg.iter(f"{SVG}text"))
    title = next(i for i, t in enumerate(texts) if (t.text or "").startswith("heading error"))
    ticks = [t for t in texts[title + 1:] if t.get("text-anchor") == "end"]
    return [float(t.text) for t in ticks]


def test_the_heading_error_panel_is_scaled_to_the_calibrated_methods():
    names = [GYRO_ONLY, RAW_FUSION, "fusion + a.json (kondo-2)", "fusion + b.json (refined)"]
    errors = {GYRO_ONLY: 8.0, RAW_FUSION: 20.0, names[2]: 0.8, names[3]: 0.3}
    svg_text = validation_svg(report_with(names, errors))
    ticks = heading_error_ticks(ElementTree.fromstring(svg_text))
    assert 0.8 <= max(ticks) <= 2.0 and -2.0 <= min(ticks) <= -0.8   # was: +-20 deg
    entries = dict((text.split("(off")[0].strip(), text) for _, text in
                   legend_texts(ElementTree.fromstring(svg_text)))
    assert "off the scale in heading error" in entries[RAW_FUSION]
    assert "off the scale in heading error" in entries[GYRO_ONLY]
    assert "off the scale" not in entries[names[2]] + entries[names[3]]


# -- fault 11: the ahead-of-time loader -------------------------------------------------------

def test_jit_backend_returns_in_a_fresh_interpreter():
    """``from magcal import _jit; _jit.backend()`` first: the loader imported the kernels'
    package while holding the lock their decoration asks for (it never returned)."""
    done = subprocess.run([sys.executable, "-c", "from magcal import _jit; "
                           "print(_jit.backend())"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() in ("aot", "jit")
