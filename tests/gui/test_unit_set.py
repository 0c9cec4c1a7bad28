"""Several units in one session, in the set window, against emulated units (one per seed, each
on its own pty + pyserial): connect all, guided motion, compute all, export the set; a unit
unplugged mid-motion; a refused unit among good ones."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from magcal import library
from magcal.device import emulator
from magcal.profile import read_profile
from magcal.recording import load_recording
from magcal.unit_set import needs_motion

pytestmark = pytest.mark.gui
CONNECT_TIMEOUT_MS = 20000
MOTION_TIMEOUT_MS = 90000   # 50-70 s motions at 5x on a loaded 2-core machine
COMPUTE_TIMEOUT_MS = 180000
SET_KEYS = {"format", "format_version", "created_utc", "software", "subject", "profiles"}
ENTRY_KEYS = {"unit_id", "segment", "method", "recording", "profile", "verdict", "refused"}


def connect(window, qtbot, athlete="A017"):
    window.setup.athlete.setText(athlete)
    window.setup.connect_button.click()
    assert window.stack.currentWidget() is window.live
    qtbot.waitUntil(lambda: all(u.stats().samples > 50 for u in window.units),
                    timeout=CONNECT_TIMEOUT_MS)


def ready(window, index: int) -> bool:
    guidance = window.guidance.get(index)
    return bool(guidance and guidance.ready)


def compute(window, qtbot):
    window.live.stop_button.click()
    qtbot.waitUntil(lambda: window.stack.currentWidget() is window.results,
                    timeout=COMPUTE_TIMEOUT_MS)


def summary_column(window, column: int) -> list[str]:
    table = window.summary.table
    return [table.item(row, column).text() for row in range(table.rowCount())]


def check_set(folder: Path, expected_units: list[str]) -> dict:
    """set.json against CONTRACTS.md 3: keys, relative profile paths that load, verdicts."""
    doc = json.loads((folder / "set.json").read_text())
    assert SET_KEYS <= set(doc) and doc["format"] == "magcal-profile-set"
    assert doc["format_version"] == 1
    assert [e["unit_id"] for e in doc["profiles"]] == expected_units
    for entry in doc["profiles"]:
        assert ENTRY_KEYS <= set(entry)
        assert (entry["profile"] is None) == (entry["refused"] is not None)
        if entry["profile"]:
            assert not Path(entry["profile"]).is_absolute()
            profile = read_profile(folder / entry["profile"])  # validates it
            assert profile["quality"]["verdict"] == entry["verdict"]
            assert profile["method"] == entry["method"]
            assert profile["sensor"]["unit_id"] == entry["unit_id"]
            assert profile["subject"]["segment"] == entry["segment"]
            assert (folder / entry["recording"]).name == entry["recording"]
    return doc


def test_three_units_connected_guided_computed_and_exported(make_set_window, qtbot, tmp_path,
                                                            screenshot):
    window = make_set_window(3)
    assert [m.segment_label for m in window.setup.members()] == ["pelvis", "left thigh",
                                                                  "right thigh"]
    screenshot(window, "set-1-units")
    connect(window, qtbot)
    truths = [u.acquisition.emulator.truth for u in window.units]
    assert len({tuple(t.offset) for t in truths}) == 3, "each seed is its own unit"
    window.live.start_button.click()
    qtbot.waitUntil(lambda: any(window.guidance.values()), timeout=MOTION_TIMEOUT_MS)
    assert window.live.instruction.text().startswith(("Pelvis (SIM-0001)", "Left thigh",
                                                      "Right thigh"))
    qtbot.waitUntil(lambda: all(ready(window, i) for i in range(3)), timeout=MOTION_TIMEOUT_MS)
    window._refresh_guidance_view()
    assert window.live.instruction.text() == "Every unit has enough motion: stop and compute all."
    assert [c.readiness.text() for c in window.live.cards] == ["ready"] * 3
    assert all(c.trace.frames > 10 for c in window.live.cards), "the traces redraw live"
    screenshot(window, "set-2-live")
    compute(window, qtbot)
    assert summary_column(window, 0) == ["SIM-0001", "SIM-0002", "SIM-0003"]
    assert set(summary_column(window, 2)) <= {"pass", "warn"}
    screenshot(window, "set-4-summary")

    out = tmp_path / "set"
    window.export(out)
    doc = check_set(out, ["SIM-0001", "SIM-0002", "SIM-0003"])
    assert doc["subject"] == {"athlete_id": "A017"}
    for entry, truth in zip(doc["profiles"], truths, strict=True):
        profile = read_profile(out / entry["profile"])
        field = float(np.mean(np.diag(truth.soft_iron)))  # raw units per unit field
        error = np.abs(np.asarray(profile["calibration"]["offset"]) - truth.offset)
        assert error.max() < 0.05 * field, f"{entry['unit_id']}: offset off by {error}"
        recorded = load_recording(window.recording_folder / entry["recording"])
        assert recorded.meta["athlete_id"] == "A017"
        assert recorded.meta["segment"] == entry["segment"]

    library_doc = window.export(to_library=True)
    entries = library.list_library()
    assert sorted(entries) == ["SIM-0001", "SIM-0002", "SIM-0003"]
    assert [e["profile"].startswith("../../profiles/") for e in library_doc["profiles"]] == \
        [True] * 3
    check_set(window.set_folder, ["SIM-0001", "SIM-0002", "SIM-0003"])

    window.show_unit(1)
    assert window.results.currentWidget() is window.drill
    assert window.unit_results.table1.columnCount() >= 3
    assert window.unit_results.context.session.segment_label == "left thigh"  # its own report
    screenshot(window, "set-5-unit")
    report = window.write_report(tmp_path / "set-report.pdf")
    assert report.read_bytes().startswith(b"%PDF")


def test_unplugged_unit_keeps_its_recording_while_the_others_go_on(make_set_window, qtbot,
                                                                   tmp_path):
    window = make_set_window(3)
    connect(window, qtbot)
    window.units[1].options["unplug_after"] = 4.0  # from the start of the motion
    window.live.start_button.click()
    qtbot.waitUntil(lambda: window.units[1].state == "disconnected", timeout=CONNECT_TIMEOUT_MS)
    assert "SIM-0002" in window.messages.text and "kept" in window.messages.text
    assert window.units[0].connected and window.units[2].connected
    kept = window.units[1].recording_path
    recording = load_recording(kept)
    assert len(recording) > 0 and recording.meta["unit_id"] == "SIM-0002"
    qtbot.waitUntil(lambda: window.live.cards[1].readiness.text().startswith("disconnected"),
                    timeout=5000)
    qtbot.waitUntil(lambda: ready(window, 0) and ready(window, 2), timeout=MOTION_TIMEOUT_MS)
    samples = [u.stats().samples for u in window.units]
    qtbot.waitUntil(lambda: window.units[0].stats().samples > samples[0], timeout=5000)
    assert window.units[1].stats().samples == samples[1], "the unplugged unit stays quiet"
    assert needs_motion([u.member for u in window.units], window.guidance,
                        window.controller.gone) == []
    compute(window, qtbot)
    doc = window.export(tmp_path / "set")
    check_set(tmp_path / "set", ["SIM-0001", "SIM-0002", "SIM-0003"])
    assert doc["profiles"][0]["profile"] and doc["profiles"][2]["profile"]
    assert load_recording(kept).duration == recording.duration, "the kept file is unchanged"


def test_refused_unit_among_good_ones(make_set_window, qtbot, tmp_path, monkeypatch,
                                     screenshot):
    """Unit 3's emulated motion turns about one axis only: the excitation check refuses it;
    the summary and set.json say why, and the two others export."""
    original = emulator.simulation_config

    def yaw_only_for_seed_3(sensor, rate_hz, seed=0):
        config = original(sensor, rate_hz, seed)
        return config.with_overrides(motion="yaw-only") if seed == 3 else config

    monkeypatch.setattr(emulator, "simulation_config", yaw_only_for_seed_3)
    window = make_set_window(3)
    connect(window, qtbot)
    window.live.start_button.click()
    qtbot.waitUntil(lambda: ready(window, 0) and ready(window, 1), timeout=MOTION_TIMEOUT_MS)
    qtbot.waitUntil(lambda: window.guidance.get(2) is not None
                    and window.guidance[2].duration_s > 20, timeout=MOTION_TIMEOUT_MS)
    assert not window.guidance[2].can_calibrate
    window._refresh_guidance_view()
    assert window.live.instruction.text().startswith("Right thigh (SIM-0003)")
    assert window.live.waiting.text() == "Still need motion: SIM-0003"
    compute(window, qtbot)
    verdicts, remarks = summary_column(window, 2), summary_column(window, 5)
    assert verdicts[2] == "refused" and set(verdicts[:2]) <= {"pass", "warn"}
    cause = window.outcomes[2].cause
    assert "rotat" in cause.lower() and remarks[2] == cause
    doc = window.export(tmp_path / "set")
    check_set(tmp_path / "set", ["SIM-0001", "SIM-0002", "SIM-0003"])
    assert [bool(e["profile"]) for e in doc["profiles"]] == [True, True, False]
    assert doc["profiles"][2]["refused"] == cause
    assert sorted(p.name for p in (tmp_path / "set").iterdir()) == [
        "SIM-0001.json", "SIM-0002.json", "set.json"]
    screenshot(window, "set-4-summary-refused")
    report = window.write_report(tmp_path / "set-report.pdf")
    if shutil.which("pdftotext"):
        text = subprocess.run(["pdftotext", str(report), "-"], capture_output=True, text=True,
                              check=True).stdout
        flat = " ".join(text.split())
        for section in ("SIM-0001: pelvis", "SIM-0002: femur_l (left thigh)",
                        "SIM-0003: femur_r (right thigh)"):  # as the set window names them
            assert section in flat
        assert "SIM-0001.json" in flat and "SIM-0002.json" in flat  # the exported profiles
        assert "SIM-0003.json" not in flat
        assert flat.count("rotation about one axis only") >= 2  # the summary and its section


def test_body_map_click_assigns_the_selected_unit_and_a_slip_is_caught(make_set_window, qtbot):
    from PySide6.QtCore import Qt
    window = make_set_window(2)
    setup = window.setup
    setup.table.selectRow(1)
    body_map = setup.body_map
    _, _, a, b = next(s for s in body_map._segments() if s[:2] == ("shank", "right"))
    qtbot.mouseClick(body_map, Qt.MouseButton.LeftButton, pos=((a + b) / 2).toPoint())
    assert setup.members()[1].segment_label == "right shank"
    _, _, a, b = next(s for s in body_map._segments() if s[:2] == ("pelvis", ""))
    qtbot.mouseClick(body_map, Qt.MouseButton.LeftButton, pos=((a + b) / 2).toPoint())
    assert [m.segment_label for m in setup.members()] == ["pelvis", "pelvis"]
    setup.connect_button.click()
    assert window.stack.currentWidget() is setup, "two units on one segment: not connected"
    assert "pelvis: more than one unit" in window.messages.text
    assert not any(u.connected for u in window.units)


def test_units_without_ptys_stream_over_loopback_sockets(make_set_window, qtbot, monkeypatch):
    monkeypatch.setenv(emulator.TRANSPORT_ENV, "socket")
    window = make_set_window(2)
    connect(window, qtbot)
    assert all(u.acquisition.port.startswith("socket://127.0.0.1:") for u in window.units)
    qtbot.waitUntil(lambda: [u.acquisition.device_info.get("unit_id") for u in window.units]
                    == ["SIM-0001", "SIM-0002"], timeout=CONNECT_TIMEOUT_MS)
    assert all(u.losses == 0 for u in window.units)


def test_the_main_window_opens_the_set_window(make_window, qtbot):
    from magcal_studio.__main__ import parse_args
    from magcal_studio.unit_set.window import UnitSetWindow
    assert parse_args(["--units", "3", "--simulated"]).units == 3
    main = make_window(autoconnect=False)
    action = next(a for a in main.menuBar().actions()[0].menu().actions()
                  if a.text().replace("&", "") == "Calibrate a set of units...")
    action.trigger()
    set_window = main.unit_set
    qtbot.addWidget(set_window)
    assert isinstance(set_window, UnitSetWindow) and set_window.isVisible()
    assert len(set_window.setup.members()) == 3
    set_window.close()


def test_a_unit_that_says_it_is_another_one_is_named_on_its_card(make_set_window, qtbot):
    window = make_set_window(2, unit_options={1: {"unit_id": "SIM-0099"}})
    connect(window, qtbot)
    card = window.live.cards[1]
    qtbot.waitUntil(lambda: "says it is SIM-0099" in card.title(), timeout=CONNECT_TIMEOUT_MS)
    assert card.title().startswith("SIM-0002: femur_l (left thigh)")
    assert window.live.cards[0].title() == "SIM-0001: pelvis"


def test_live_buffer_keeps_every_sample_in_order_and_live_analysis_sees_at_most_50_hz():
    from magcal.device import Samples
    from magcal_studio.unit_set.buffer import COMPACT_BLOCKS, LiveBuffer, recording_of
    buffer, rate, n = LiveBuffer(), 200.0, 7
    for k in range(COMPACT_BLOCKS + 40):  # more blocks than kept apart: joined on the way
        t = (np.arange(n) + k * n) / rate
        buffer.append(Samples(t, np.ones((n, 3)), np.ones((n, 3)), np.ones((n, 3)), t))
    full = recording_of(buffer.snapshot())
    assert buffer.samples == len(full) == (COMPACT_BLOCKS + 40) * n
    np.testing.assert_allclose(np.diff(full.time), 1 / rate)
    live = recording_of(buffer.snapshot(), 50.0)
    np.testing.assert_allclose(np.diff(live.time), 4 / rate)
    assert len(buffer.snapshot()) < COMPACT_BLOCKS + 40
