"""The set logic without Qt (magcal.unit_set): walk order through the segments, which units
still need motion, and exporting a set (profiles + set.json, CONTRACTS.md 3) to a folder or
the library, with a real recording, a simulated one and a refused (yaw-only) one."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from magcal import library
from magcal.errors import InputError
from magcal.guidance import Guidance
from magcal.profile import read_profile
from magcal.session import Session
from magcal.simulate import SimulationConfig, simulate
from magcal.unit_set import (
    SetMember,
    UnitOutcome,
    default_members,
    duplicate_segments,
    export_set,
    needs_motion,
    next_instruction,
    read_set,
    readiness_summary,
    segment_walk,
)

REAL = "phone_iPhone4S_calibration_d2.csv.gz"


def advice(ready: bool, hint: str = "Swing the leg forward and back.") -> Guidance:
    zeros = np.zeros(3)
    return Guidance(30.0, zeros, zeros, np.zeros(100, dtype=int), 0.0, True, "", ready, hint)


def test_walk_goes_proximal_to_distal_legs_first_left_before_right():
    members = [SetMember("A", "forearm", "left"), SetMember("B", "head"),
               SetMember("C", "thigh", "right"), SetMember("D", "pelvis"),
               SetMember("E", "thigh", "left")]
    assert [members[i].unit_id for i in segment_walk(members)] == ["D", "E", "C", "A", "B"]


def test_axial_segments_have_no_side_and_unknown_segments_are_refused():
    assert SetMember("A", "pelvis", "left").segment_label == "pelvis"
    assert SetMember("A", "shank", "right").segment_label == "right shank"
    with pytest.raises(ValueError, match="unknown segment"):
        SetMember("A", "tail")


def test_default_placement_of_a_lab_set():
    members = default_members(17)
    labels = [m.segment_label for m in members]
    assert labels[:7] == ["pelvis", "left thigh", "right thigh", "left shank", "right shank",
                          "left foot", "right foot"]
    assert len(set(labels[:15])) == 15 and len(members) == 17
    assert duplicate_segments(members) == ["left thigh", "pelvis"]
    assert duplicate_segments(members[:15]) == []


def test_the_first_unit_in_walk_order_that_needs_motion_is_named_with_its_hint():
    members = [SetMember("S1", "shank", "left"), SetMember("P", "pelvis"),
               SetMember("T", "thigh", "left")]
    guidance = {0: advice(False, "Bend and stretch the knee."), 1: advice(True), 2: None}
    assert needs_motion(members, guidance) == [2, 0]
    assert next_instruction(members, guidance) == ("Left thigh (T): Start moving it. "
                                                   "(1 more unit after it)")
    guidance[2] = advice(True)
    assert next_instruction(members, guidance) == "Left shank (S1): Bend and stretch the knee."
    assert readiness_summary(members, guidance) == "2 of 3 units ready"


def test_a_disconnected_unit_no_longer_needs_motion():
    members = [SetMember("P", "pelvis"), SetMember("T", "thigh", "left")]
    guidance = {0: advice(True), 1: advice(False)}
    assert needs_motion(members, guidance, gone={1}) == []
    assert next_instruction(members, guidance, gone={1}).startswith("Every unit has enough")
    assert readiness_summary(members, guidance, gone={1}) == "1 of 2 units ready, 1 disconnected"
    assert next_instruction(members, {}, gone={0, 1}).startswith("No unit is streaming")


@pytest.fixture(scope="module")
def outcomes(data_dir, tmp_path_factory):
    """A real recording, a simulated unit, and a yaw-only motion (refused), as three units."""
    folder = tmp_path_factory.mktemp("recordings")
    good, _ = simulate(SimulationConfig(duration_s=40, rate_hz=50), seed=4)
    degenerate, _ = simulate(SimulationConfig(duration_s=30, rate_hz=50, motion="yaw-only"),
                             seed=5)
    paths = [data_dir / REAL, good.save(folder / "SIM-0004.csv"),
             degenerate.save(folder / "SIM-0005.csv")]
    members = [SetMember("PHONE", "forearm", "left"), SetMember("SIM-0004", "pelvis"),
               SetMember("SIM-0005", "thigh", "right")]
    result = []
    for member, path in zip(members, paths, strict=True):
        session = Session.open(path, {"unit_id": member.unit_id, "segment": member.body})
        result.append(UnitOutcome(member, Path(path), session.run(["1", "ellipsoid"])))
    return result


def test_export_writes_each_good_unit_and_names_the_refused_one(outcomes, tmp_path):
    assert [o.cause == "" for o in outcomes] == [True, True, False]
    assert outcomes[2].verdict == "refused" and "rotat" in outcomes[2].cause.lower()
    doc = export_set(outcomes, tmp_path / "set", athlete_id="A017")
    on_disk = json.loads((tmp_path / "set" / "set.json").read_text())
    assert on_disk == json.loads(json.dumps(doc))
    assert on_disk["format"] == "magcal-profile-set" and on_disk["format_version"] == 1
    assert on_disk["subject"] == {"athlete_id": "A017"}
    entries = on_disk["profiles"]
    assert [e["unit_id"] for e in entries] == ["PHONE", "SIM-0004", "SIM-0005"]
    assert [e["segment"] for e in entries] == ["radius_l", "pelvis", "femur_r"]  # OpenSim's
    assert [e["recording"] for e in entries] == [REAL, "SIM-0004.csv", "SIM-0005.csv"]
    assert entries[2]["profile"] is None and entries[2]["refused"] == outcomes[2].cause
    assert sorted(p.name for p in (tmp_path / "set").iterdir()) == [
        "SIM-0004.json", "phone_iPhone4S_calibration_d2.json", "set.json"]
    for entry, outcome in zip(entries[:2], outcomes[:2], strict=True):
        profile = read_profile(tmp_path / "set" / entry["profile"])
        assert entry["refused"] is None
        assert profile["method"] == entry["method"]
        assert profile["quality"]["verdict"] == entry["verdict"] in ("pass", "warn")
        assert profile["sensor"]["unit_id"] == entry["unit_id"]
        assert profile["subject"]["segment"] == entry["segment"]
        recommended = outcome.session.results[outcome.method].calibration
        np.testing.assert_allclose(profile["calibration"]["offset"], recommended.offset)


def test_export_to_the_library_points_to_the_library_profiles(outcomes, tmp_path, monkeypatch):
    monkeypatch.setenv(library.DATA_DIR_ENV, str(tmp_path / "data"))
    folder = tmp_path / "data" / "sets" / "one"
    export_set(outcomes, folder, to_library=True)
    doc = read_set(folder / "set.json")
    paths = [e["profile_path"] for e in doc["profiles"]]
    assert paths[2] is None
    assert all(p.is_file() and library.profiles_dir() in p.parents for p in paths[:2])
    assert sorted(library.list_library()) == ["PHONE", "SIM-0004"]
    assert all(not Path(e["profile"]).is_absolute() for e in doc["profiles"][:2])


def test_an_unwritable_folder_is_refused_before_anything_is_written(outcomes, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(InputError, match="choose another folder"):
        export_set(outcomes, blocker / "set")
    assert blocker.read_text() == "not a folder"
