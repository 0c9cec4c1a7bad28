"""The session layer: one set of rules for the command line and the app."""

from __future__ import annotations

import json

import numpy as np
import pytest

from magcal.calibration import METHOD_IDS, method_info
from magcal.cli import main
from magcal.errors import InputError
from magcal.session import PREFERENCE, Session, session_fields
from magcal.simulate import SimulationConfig, simulate


@pytest.fixture(scope="module")
def paper_csv(tmp_path_factory, paper_sim):
    recording = paper_sim[0].slice(0)  # a copy, metadata included
    recording.meta.update(unit_id="IMU-07", mag_unit="counts", athlete_id="A017")
    path = tmp_path_factory.mktemp("session") / "cal.csv"
    recording.save(path)
    return path


@pytest.fixture(scope="module")
def poor_csv(tmp_path_factory):
    """10 s of the calibration motion's second phase: rotation about one body axis, few
    field directions (the ellipsoid fit then misses the x gain by ~8 %)."""
    recording, _ = simulate(SimulationConfig(), seed=1)
    n = int(10 * recording.rate_hz)
    path = tmp_path_factory.mktemp("poor") / "poor.csv"
    recording.slice(2 * n, 3 * n).save(path)
    return path


def test_profile_fields_come_from_metadata_and_overrides_only():
    sensor, subject = session_fields({"unit_id": "IMU-07", "mag_unit": "uT", "side": ""},
                                     {"segment": "left shank", "unit_id": ""})
    assert sensor == {"unit_id": "IMU-07", "mag_unit": "uT"}  # no model invented
    assert subject == {"segment": "left shank"}               # empty side left out
    assert session_fields({"unit_id": "A"}, {"unit_id": "B"})[0] == {"unit_id": "B"}


def test_real_recording_in_uT_gets_no_default_sensor(data_dir, tmp_path):
    out = tmp_path / "p.json"
    assert main(["calibrate", str(data_dir / "phone_more" / "phone_Nexus5_d4_calibration.csv.gz"),
                 "--method", "ellipsoid", "-o", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert "Kondo" not in json.dumps(doc["sensor"]) and doc["sensor"].get("mag_unit") != "counts"
    assert doc["source"]["sha256"] and doc["quality"]["verdict"] in ("pass", "warn")


def test_cli_and_app_write_identical_profiles(paper_csv, tmp_path):
    from magcal_studio import tasks  # the app's worker functions (Qt-free)

    out = tmp_path / "cli.json"
    assert main(["calibrate", str(paper_csv), "--method", "2", "-o", str(out)]) == 0
    cli = json.loads(out.read_text())
    result = tasks.compute_session(paper_csv, lambda *a: None, lambda: None)
    app = json.loads(json.dumps(result.session.profile("2")))
    for doc in (cli, app):
        doc.pop("created_utc")
    assert cli == app
    assert cli["sensor"] == {"unit_id": "IMU-07", "mag_unit": "counts"}
    assert cli["subject"] == {"athlete_id": "A017"}
    assert cli["source"]["metadata"]["unit_id"] == "IMU-07"


def test_methods_share_one_motion_check_and_one_ellipsoid_fit(paper_sim, monkeypatch):
    import magcal.calibration as calibration

    calls = {"excitation": 0, "ellipsoid": 0}
    for name, key in (("check_excitation", "excitation"), ("ellipsoid_calibration", "ellipsoid")):
        original = getattr(calibration, name)

        def counted(*args, _original=original, _key=key, **kw):
            calls[_key] += 1
            return _original(*args, **kw)

        monkeypatch.setattr(calibration, name, counted)
    session = Session(paper_sim[0]).run(METHOD_IDS)
    assert set(session.calibrations) == set(METHOD_IDS)
    assert calls == {"excitation": 1, "ellipsoid": 1}


def test_table1_rows_in_the_papers_order_with_what_refined_adds(paper_sim):
    session = Session(paper_sim[0]).run(["1", "2", "refined"])
    rows = session.table1()
    labels = [r.label for r in rows]
    assert labels[:9] == ["Gx", "Gy", "Gz", "Bx", "By", "Bz", "psi", "theta", "phi"]
    assert {"Sxy", "gyro bias x", "mag lag"} <= set(labels)
    by_label = {r.label: r for r in rows}
    assert by_label["psi"].cells["1"] is None and by_label["Sxy"].cells["2"] is None
    # the gyro bias and lag removed before the paper's methods, with their 1-sigma
    assert by_label["gyro bias x"].cells["1"].sigma > 0
    assert by_label["mag lag"].cells["2"].value == 0.0  # not resolved here: left as recorded
    lag = by_label["mag lag"].cells["refined"]
    assert abs(lag.value) < 5 * lag.sigma + 1.0  # the paper scenario has no lag (ms)
    gx = by_label["Gx"].texts()
    assert len({t.split(".")[1].split()[0].__len__() for t in gx.values()}) == 1  # one precision


def test_poor_motion_fails_the_verdict_and_is_refused_unless_accepted(poor_csv, tmp_path,
                                                                      capsys):
    out = tmp_path / "p.json"
    assert main(["calibrate", str(poor_csv), "--method", "ellipsoid", "-o", str(out)]) == 3
    err = capsys.readouterr().err
    assert "verdict fail" in err and "rotation per body axis" in err and "add that motion" in err
    assert not out.exists()
    assert main(["calibrate", str(poor_csv), "--method", "ellipsoid", "-o", str(out),
                 "--accept-poor"]) == 0
    doc = json.loads(out.read_text())
    assert doc["quality"]["verdict"] == "fail"
    failed = [c for c in doc["quality"]["checks"] if c["verdict"] == "fail"]
    assert failed and all(set(c) == {"name", "verdict", "value", "limit", "message", "unit",
                                     "fail_limit"}
                          for c in doc["quality"]["checks"])


def test_cli_prints_the_verdict_and_every_check(paper_csv, tmp_path, capsys):
    assert main(["calibrate", str(paper_csv), "--method", "2", "-o",
                 str(tmp_path / "p.json")]) == 0
    out = capsys.readouterr().out
    assert "verdict pass" in out and "field directions covered" in out
    assert out.index("psi") < out.index("theta") < out.index("phi")


def test_recommendation_never_picks_a_failed_calibration(paper_sim, poor_csv):
    good = Session(paper_sim[0]).run(METHOD_IDS)
    advice = good.recommendation()
    assert advice.method == PREFERENCE[0] and "(verdict pass)" in advice.reason
    poor = Session.open(poor_csv).run(["ellipsoid", "1"])
    assert poor.recommendation().method is None
    assert "more directions" in poor.recommendation().reason


def test_validation_trial_decides_the_recommendation(paper_sim):
    # two methods with the same verdict (method 1 warns here: its model has no alignment)
    session = Session(paper_sim[0]).run(["2", "refined"])
    assert session.results["2"].verdict == session.results["refined"].verdict
    trial, _ = simulate(SimulationConfig(motion="validation", duration_s=30.0), seed=5)
    report = session.validate(trial)
    heading = {row.name: row.heading_rmse_deg for row in report.rows}
    advice = session.recommendation()
    assert "validation trial" in advice.reason
    best = min(("2", "refined"), key=lambda m: heading[f"fusion + {method_info(m).label}"]
               if f"fusion + {method_info(m).label}" in heading else np.inf)
    assert advice.method == best


def test_profile_is_built_once_per_method(paper_sim):
    session = Session(paper_sim[0]).run(["2"])
    assert session.profile("kondo-2") is session.profile("method 2")
    with pytest.raises(InputError):
        session.profile("4")


def test_profile_set_writes_good_units_and_lists_the_refused(paper_csv, poor_csv, tmp_path,
                                                             capsys):
    still, _ = simulate(SimulationConfig(motion="static", duration_s=10.0), seed=2)
    still.meta["unit_id"] = "IMU-09"
    still_csv = tmp_path / "still.csv"
    still.save(still_csv)
    out = tmp_path / "set"
    status = main(["calibrate", str(paper_csv), str(still_csv), str(poor_csv), "--method", "2",
                   "-o", str(out), "--jobs", "2"])
    assert status == 3
    doc = json.loads((out / "set.json").read_text())
    assert doc["format"] == "magcal-profile-set" and doc["format_version"] == 1
    entries = {e["recording"]: e for e in doc["profiles"]}
    assert entries["cal.csv"]["profile"] == "cal.json" and entries["cal.csv"]["refused"] is None
    assert json.loads((out / "cal.json").read_text())["sensor"]["unit_id"] == "IMU-07"
    still_entry = entries["still.csv"]
    assert still_entry["profile"] is None and "hardly moved" in still_entry["refused"]
    assert entries["still.csv"]["unit_id"] == "IMU-09"
    assert entries["poor.csv"]["verdict"] == "fail" and not (out / "poor.json").exists()
    assert {"unit_id", "segment", "method", "recording", "profile", "verdict",
            "refused"} <= set(entries["cal.csv"])
    assert "2 of 3 units refused" in capsys.readouterr().err
