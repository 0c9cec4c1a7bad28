"""File > Import: the dialog runs the core importer on a worker and offers the result."""

from __future__ import annotations

import pytest

from magcal.cli import main
from magcal.recording import load_recording
from magcal_studio.import_dialog import ImportDialog
from magcal_studio.workers import JobRunner
from tests.test_lab_formats import new_header, write_mt_export


@pytest.fixture
def take_files(tmp_path):
    files = []
    for seed, device in enumerate(("00B421AF", "00B421E6")):
        main(["simulate", str(tmp_path / f"s{seed}.csv"), "--duration", "5", "--seed",
              str(seed)])
        files.append(write_mt_export(tmp_path / f"walk-000_{device}.txt",
                                     load_recording(tmp_path / f"s{seed}.csv"),
                                     comments=new_header(device)))
    return files


def test_import_dialog_imports_a_take_and_opens_one(qtbot, tmp_path, take_files):
    dialog = ImportDialog(JobRunner())
    qtbot.addWidget(dialog)
    dialog.files.setText("; ".join(str(f) for f in take_files))
    dialog.segments.setText("00B421AF=pelvis, 00B421E6=tibia_r")
    dialog.folder.setText(str(tmp_path / "imported"))
    assert not dialog.column_map.isEnabled()       # MT Manager exports name their columns
    dialog.start_import()
    qtbot.waitUntil(lambda: dialog.outcome == "imported", timeout=20000)
    assert dialog.written.count() == 2
    assert load_recording(tmp_path / "imported" / "00B421E6.csv").meta["segment"] == "tibia_r"
    with qtbot.waitSignal(dialog.open_requested) as opened:
        dialog.written.setCurrentRow(1)
        dialog.open_button.click()
    assert opened.args == [str(tmp_path / "imported" / "00B421E6.csv")]


def test_import_dialog_shows_why_a_file_is_refused(qtbot, tmp_path):
    main(["simulate", str(tmp_path / "rec.csv"), "--duration", "5"])
    dialog = ImportDialog(JobRunner())
    qtbot.addWidget(dialog)
    dialog.files.setText(str(tmp_path / "rec.csv"))
    dialog.folder.setText(str(tmp_path / "out"))
    dialog.start_import()
    qtbot.waitUntil(lambda: dialog.outcome == "failed", timeout=20000)
    assert "not an MT Manager export" in dialog.status.text()
    assert not (tmp_path / "out").exists()
    dialog.format.setCurrentIndex(dialog.format.findData("columns"))  # the map is asked for
    assert dialog.column_map.isEnabled()
    dialog.start_import()
    qtbot.waitUntil(lambda: dialog.outcome == "failed" and "--map" in dialog.status.text(),
                    timeout=20000)


def test_file_menu_opens_the_import_dialog(make_window, qtbot):
    window = make_window()
    file_menu = window.menuBar().actions()[0].menu()
    action = next(a for a in file_menu.actions() if a.text() == "&Import...")
    action.trigger()
    dialog = window.findChild(ImportDialog)
    assert dialog is not None and dialog.isVisible()
    dialog.close()


def test_import_dialog_offers_apdm_one_recording_per_sensor(qtbot, tmp_path, data_dir):
    source = data_dir / "vendor" / "apdm" / "apdm_format7.csv"
    if not source.is_file():
        pytest.skip(f"no APDM export at {source}")
    dialog = ImportDialog(JobRunner())
    qtbot.addWidget(dialog)
    dialog.format.setCurrentIndex(dialog.format.findData("apdm"))
    assert not dialog.column_map.isEnabled() and not dialog.rate.isEnabled()
    dialog.files.setText(str(source))
    dialog.folder.setText(str(tmp_path / "apdm"))
    dialog.start_import()
    qtbot.waitUntil(lambda: dialog.outcome == "imported", timeout=20000)
    assert dialog.written.count() == 6                  # six Opal sensors in the take
    lumbar = load_recording(tmp_path / "apdm" / "Lumbar.csv")
    assert (lumbar.meta["unit_id"], lumbar.meta["segment"]) == ("5718", "Lumbar")


def test_import_dialog_passes_the_update_rate(qtbot, tmp_path, data_dir):
    source = data_dir / "vendor" / "xsens" / "MT_01200454_000-000_00B40DE4.txt"
    if not source.is_file():
        pytest.skip(f"no MT Manager export at {source}")
    dialog = ImportDialog(JobRunner())
    qtbot.addWidget(dialog)
    dialog.files.setText(str(source))
    dialog.folder.setText(str(tmp_path / "x"))
    dialog.start_import()                               # no time base: the rate is asked for
    qtbot.waitUntil(lambda: dialog.outcome == "failed", timeout=20000)
    assert "--rate" in dialog.status.text()
    dialog.rate.setText("100")
    dialog.start_import()
    qtbot.waitUntil(lambda: dialog.outcome == "imported", timeout=20000)
    assert load_recording(tmp_path / "x" / "00B40DE4.csv").time[1] == pytest.approx(0.01)


def test_import_dialog_segment_field_is_the_session_pages(qtbot, make_window, tmp_path,
                                                          take_files):
    """OpenSim's body names with the operator's words beside them, the very field of the
    session page; Add puts UNIT=BODY into the per-unit list for a take of several units."""
    from magcal_studio.widgets.segment_picture import SegmentField
    session_field = make_window(autoconnect=False).session_page.segment
    dialog = ImportDialog(JobRunner())
    qtbot.addWidget(dialog)
    assert isinstance(dialog.segment, SegmentField)
    offered = [dialog.segment.itemText(i) for i in range(1, dialog.segment.count())]
    assert offered == [session_field.itemText(i) for i in range(session_field.count())]
    assert "femur_r \u2014 right thigh" in offered
    assert dialog.segment.body() == "" and dialog.segment_items() == []  # none forced
    dialog.files.setText("; ".join(str(f) for f in take_files))
    dialog.folder.setText(str(tmp_path / "imported"))
    dialog.unit.setText("00B421AF")
    dialog.segment.set_segment("pelvis")
    dialog.add_segment()
    assert dialog.segments.text() == "00B421AF=pelvis" and dialog.segment.body() == ""
    dialog.unit.setText("00B421E6")
    dialog.segment.set_segment("shank", "right")  # chosen, not added: imported all the same
    assert dialog.segment_items() == ["00B421AF=pelvis", "00B421E6=tibia_r"]
    dialog.start_import()
    qtbot.waitUntil(lambda: dialog.outcome == "imported", timeout=20000)
    assert load_recording(tmp_path / "imported" / "00B421AF.csv").meta["segment"] == "pelvis"
    assert load_recording(tmp_path / "imported" / "00B421E6.csv").meta["segment"] == "tibia_r"


def test_import_dialog_one_export_takes_the_chosen_segment(qtbot, tmp_path, take_files):
    dialog = ImportDialog(JobRunner())
    qtbot.addWidget(dialog)
    dialog.files.setText(str(take_files[0]))
    dialog.folder.setText(str(tmp_path / "one"))
    dialog.segment.set_segment("thigh", "left")
    dialog.start_import()
    qtbot.waitUntil(lambda: dialog.outcome == "imported", timeout=20000)
    assert load_recording(tmp_path / "one" / "00B421AF.csv").meta["segment"] == "femur_l"
