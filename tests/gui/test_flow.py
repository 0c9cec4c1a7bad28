"""The whole guided flow against the emulated unit (real pty + pyserial): connect, session,
hold still, motion, compute, results, export; and what happens when things go wrong."""

from __future__ import annotations

import numpy as np
import pytest
from PySide6.QtGui import QImage
from scipy.spatial.transform import Rotation

from magcal.calibration import METHODS, calibrate
from magcal.profile import read_profile
from magcal.recording import load_recording

pytestmark = pytest.mark.gui
MOTION_TIMEOUT_MS = 40000


def start_session(window, qtbot, athlete="A017", segment="forearm"):
    """From the connect page to the motion page (the hold-still step passes by itself)."""
    qtbot.waitUntil(lambda: window.context.unit.stats().samples > 50, timeout=10000)
    window.next_button.click()
    assert window.stack.currentWidget() is window.session_page
    window.session_page.athlete.setText(athlete)
    window.session_page.segment.set_segment(segment, "left")
    window.next_button.click()
    assert window.stack.currentWidget() is window.still_page
    qtbot.waitUntil(lambda: window.stack.currentWidget() is window.motion_page, timeout=15000)


def texts_fit(window) -> bool:
    """Every step name and every badge shows its whole text (nothing elided or clipped)."""
    from magcal_studio.widgets.badge import Badge
    steps = window.steps
    badges = [b for b in window.findChildren(Badge) if b.isVisible()]
    return (steps.viewport().width() >= steps.sizeHintForColumn(0) + 2 * steps.spacing()
            and all(b.width() >= b.sizeHint().width() for b in badges))


def test_guided_calibration_exports_the_profile_calibrate_gives(make_window, qtbot,
                                                                 screenshot):
    window = make_window()
    qtbot.waitUntil(lambda: window.connect_page.plots.redraws > 5, timeout=10000)
    assert window.connect_page.state.text() == "connected"
    qtbot.waitUntil(lambda: texts_fit(window), timeout=2000)
    screenshot(window, "1-connect")
    qtbot.waitUntil(lambda: window.context.unit.stats().samples > 50, timeout=10000)
    window.next_button.click()
    window.session_page.athlete.setText("A017")
    window.session_page.segment.set_segment("forearm", "right")
    screenshot(window, "2-session")
    window.next_button.click()
    screenshot(window, "3-still")
    qtbot.waitUntil(lambda: window.stack.currentWidget() is window.motion_page, timeout=15000)
    motion = window.motion_page
    qtbot.waitUntil(lambda: motion.guidance is not None and motion.guidance.ready,
                    timeout=MOTION_TIMEOUT_MS)
    assert motion.readiness.text() == "ready: you can stop"
    assert motion.hint.text() == "Enough motion recorded: you can stop now."
    assert motion.live.time, "method 1 ran live"
    qtbot.waitUntil(lambda: texts_fit(window), timeout=2000)
    screenshot(window, "4-motion")
    motion.stop_button.click()
    assert window.stack.currentWidget() is window.compute_page
    screenshot(window, "5-compute")
    qtbot.waitUntil(lambda: window.stack.currentWidget() is window.results_page, timeout=60000)
    results = window.results_page
    assert list(results.result.calibrations) == list(METHODS)
    assert results.table1.columnCount() == len(METHODS)
    assert "\u00b1" in results.table1.item(0, 0).text()
    assert results.method.currentData() == results.result.session.recommendation().method
    first = next(iter(results.result.session.results.values()))  # the CLI's checks, shown
    quality = results.quality.topLevelItem(0)
    assert quality.text(1) == first.verdict and quality.childCount() == len(first.checks)
    screenshot(window, "6-results")
    for index in range(results.tabs.count()):
        results.tabs.setCurrentIndex(index)
        screenshot(window, f"6-results-{index}-{results.tabs.tabText(index).split()[0]}")

    results.all_methods.setChecked(True)
    results.confirm_poor = lambda methods: pytest.fail(f"unexpected failed verdict: {methods}")
    paths = results.save_profiles()
    assert results.save_profiles() == paths  # saving again writes no duplicate
    assert len(paths) == len(METHODS)
    saved = load_recording(window.context.unit.last_recording)
    for path in paths:
        doc = read_profile(path)  # validates against the schema
        assert doc["subject"] == {"athlete_id": "A017", "segment": "radius_r",
                                  "side": "right"}
        assert doc["sensor"]["unit_id"] == "SIM-0001"
        method = next(m for m, cal in results.result.calibrations.items()
                      if cal.method == doc["method"])
        direct = calibrate(saved, method=method)
        np.testing.assert_allclose(doc["calibration"]["offset"], direct.offset, rtol=1e-9)
        np.testing.assert_allclose(doc["calibration"]["soft_iron"], direct.soft_iron, rtol=1e-9)
        np.testing.assert_allclose(doc["calibration"]["alignment"], direct.alignment,
                                   atol=1e-12)
    window.library.refresh()
    assert window.library.tree.topLevelItem(0).childCount() == len(METHODS)


def test_dark_palette_pages(make_window, qtbot, saved_recording, dark_palette, screenshot):
    """The plots and pictures follow a dark palette; screenshots of it for a look."""
    from PySide6.QtGui import QPalette
    window = make_window()
    qtbot.waitUntil(lambda: window.connect_page.plots.redraws > 5, timeout=10000)
    qtbot.waitUntil(lambda: texts_fit(window), timeout=2000)
    base = dark_palette.color(QPalette.ColorRole.Base)
    assert window.connect_page.plots.layout_widget.backgroundBrush().color() == base
    screenshot(window, "dark-1-connect")
    window.open_recording(saved_recording)
    qtbot.waitUntil(lambda: window.stack.currentWidget() is window.results_page, timeout=60000)
    results = window.results_page
    assert results.posture.layout_widget.backgroundBrush().color() == base
    for index in range(results.tabs.count()):
        results.tabs.setCurrentIndex(index)
        screenshot(window, f"dark-6-results-{index}-{results.tabs.tabText(index).split()[0]}")


def test_unplug_mid_motion_keeps_the_recording(make_window, qtbot):
    window = make_window()
    qtbot.waitUntil(lambda: window.context.unit.stats().samples > 50, timeout=10000)
    window.context.unit.unit_options["unplug_after"] = 3.0  # the unit restarted at "hold still"
    start_session(window, qtbot)
    motion = window.motion_page
    qtbot.waitUntil(lambda: motion.readiness.text() == "unit disconnected", timeout=15000)
    assert "disconnected" in window.messages.text
    assert "kept on disk" in window.messages.text
    assert window.connect_page.state.text() == "disconnected"
    recording = load_recording(window.context.unit.last_recording)
    assert len(recording) > 200
    assert recording.duration == pytest.approx(3.0 * 5.0, abs=1.0)  # 3 s wall at 5x
    assert motion.stop_button.text() == "Compute with what was &recorded"


def test_degenerate_motion_is_refused_with_the_reason(make_window, qtbot):
    window = make_window()
    start_session(window, qtbot)
    motion = window.motion_page
    # The scripted motion tilts about x first: stop while that is all there is.
    qtbot.waitUntil(lambda: motion.guidance is not None and motion.guidance.duration_s > 6,
                    timeout=15000)
    assert not motion.guidance.can_calibrate
    # Early in the motion that is expected (the first phase is about one axis): no red yet,
    # the reason only as a tooltip.
    assert motion.readiness.text() == "keep moving"
    assert motion.readiness.state == "idle"
    assert "rotation about one axis only" in motion.readiness.toolTip()
    assert motion.reason.text() == ""
    motion.stop_button.click()
    assert "rotation about one axis only" in window.messages.text
    compute = window.compute_page
    qtbot.waitUntil(lambda: compute.outcome == "failed", timeout=20000)
    assert "rotation about one axis only (body x)" in compute.status.text()
    assert window.stack.currentWidget() is compute
    assert compute.redo_button.isEnabled()


@pytest.fixture
def saved_recording(tmp_path):
    from magcal.simulate import SimulationConfig, simulate
    recording, _ = simulate(SimulationConfig(duration_s=60.0), seed=3)
    return recording.save(tmp_path / "offline.csv")


def test_cancel_stops_the_computation(make_window, qtbot, saved_recording):
    window = make_window(autoconnect=False)
    window.open_recording(saved_recording)
    compute = window.compute_page
    assert compute.outcome == "running"
    compute.cancel_button.click()
    qtbot.waitUntil(lambda: compute.outcome == "cancelled", timeout=20000)
    assert compute.status.text().startswith("Cancelled")
    assert window.results_page.result is None
    compute.again_button.click()  # the recording is still there: compute it after all
    qtbot.waitUntil(lambda: window.stack.currentWidget() is window.results_page,
                    timeout=60000)
    assert window.results_page.result.recording.has_reference
    assert window.results_page.table2.table2.rowCount() > 0


def test_validation_on_a_second_recording_shows_table2(make_window, qtbot, saved_recording,
                                                        tmp_path):
    from magcal.simulate import SimulationConfig, simulate
    second, _ = simulate(SimulationConfig(duration_s=40.0, motion="validation"), seed=4)
    second_path = second.save(tmp_path / "validation.csv")
    window = make_window(autoconnect=False)
    window.open_recording(saved_recording)
    qtbot.waitUntil(lambda: window.stack.currentWidget() is window.results_page, timeout=60000)
    window.validate_with(second_path)
    results = window.results_page
    qtbot.waitUntil(lambda: "validation.csv" in results.table2.title.text(), timeout=30000)
    assert "fusion + method 2" in results.table2.table2.cell_texts(0)
    assert window.results_page.tabs.currentWidget() is window.results_page.table2
    # Figs. 3-5 and the 3D replay now show the validation trial against its reference.
    assert results.figures.source == "validation.csv" and results.figures.has_reference
    assert "fusion + method 2" in results.figures.heading_error


def test_corrupt_profile_gives_a_message_not_a_crash(make_window, tmp_path):
    window = make_window(autoconnect=False)
    broken = tmp_path / "broken.json"
    broken.write_text('{"format": "magcal-profile", "format_version": 1, "calib')
    assert window.open_profile(broken) is None
    assert "broken.json" in window.messages.text
    assert window.messages.level == "error"
    assert window.isVisible()


def test_library_lists_compares_and_deletes_with_confirmation(make_window, qtbot,
                                                              saved_recording, monkeypatch):
    from PySide6.QtWidgets import QMessageBox
    window = make_window(autoconnect=False)
    window.session_page.athlete.setText("B002")  # the previous session's widgets...
    window.session_page.unit_id.setText("IMU-07")
    window.open_recording(saved_recording)  # ...do not label a recording opened from a file
    qtbot.waitUntil(lambda: window.stack.currentWidget() is window.results_page, timeout=60000)
    results = window.results_page
    results.all_methods.setChecked(True)
    results.confirm_poor = lambda methods: pytest.fail(f"unexpected failed verdict: {methods}")
    paths = results.save_profiles()
    assert results.save_profiles() == paths  # saving again writes no duplicate
    library = window.library
    library.refresh()
    unit = library.tree.topLevelItem(0)
    unit_id = load_recording(saved_recording).meta["unit_id"]
    assert unit_id != "IMU-07" and unit.text(0) == unit_id and unit.childCount() == len(paths)
    unit.child(0).setSelected(True)
    unit.child(1).setSelected(True)
    assert "B - A" in library.details.toPlainText()
    monkeypatch.setattr(QMessageBox, "question", lambda *a, **k: QMessageBox.StandardButton.No)
    library.delete_selected()
    assert all(p.exists() for p in paths)
    monkeypatch.setattr(QMessageBox, "question", lambda *a, **k: QMessageBox.StandardButton.Yes)
    library.tree.topLevelItem(0).child(0).setSelected(True)
    library.delete_selected()
    assert sum(p.exists() for p in paths) == len(paths) - 2
    assert library.tree.topLevelItem(0).childCount() == len(paths) - 2


def test_painted_orientation_view_draws_the_segment_and_follows_the_rotation(qtbot):
    """The view used where OpenGL is missing, built with GL refused (Xvfb has GL): it paints
    a scene, and a different orientation paints a different one."""
    from magcal_studio.widgets.orientation3d import BoxView, make_orientation_view
    view = make_orientation_view(force_fallback=True)
    qtbot.addWidget(view)
    assert isinstance(view, BoxView)
    view.resize(320, 320)
    view.show()
    qtbot.waitExposed(view)

    def pixels(rotation):
        view.set_rotation(rotation)
        image = view.grab().toImage().convertToFormat(QImage.Format.Format_RGB32)
        raw = np.frombuffer(image.constBits(), np.uint8, image.sizeInBytes())
        return raw.reshape(image.height(), -1, 4)[:, :image.width(), :3].copy()  # image dies

    upright = pixels(np.eye(3))
    colours, counts = np.unique(upright.reshape(-1, 3), axis=0, return_counts=True)
    drawn = np.any(upright != colours[np.argmax(counts)], axis=2)  # not the background
    assert 0.05 < drawn.mean() < 0.9  # the segment, axes and grid: neither blank nor filled
    tilted = pixels(Rotation.from_euler("x", 90, degrees=True).as_matrix())
    assert np.any(tilted != upright, axis=2).mean() > 0.02


def test_self_test_option_exits_zero(tmp_path):
    import os
    import subprocess
    import sys
    env = {**os.environ, "QT_QPA_PLATFORM": os.environ.get("QT_QPA_PLATFORM", "offscreen"),
           "MAGCAL_DATA_DIR": str(tmp_path), "XDG_CONFIG_HOME": str(tmp_path / "config")}
    done = subprocess.run([sys.executable, "-m", "magcal_studio", "--self-test"], env=env,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("self-test ok")


@pytest.mark.gl
def test_opengl_orientation_view_where_gl_works(qtbot):
    from magcal_studio.widgets.orientation3d import gl_available, make_orientation_view
    if not gl_available():
        pytest.skip("no OpenGL on this platform (offscreen): run under Xvfb")
    view = make_orientation_view()
    qtbot.addWidget(view)
    view.set_rotation(np.diag([1.0, -1.0, -1.0]))
    view.show()
    qtbot.waitExposed(view)
    assert not view.grabFramebuffer().isNull()


def test_session_details_are_required_before_recording(make_window, qtbot):
    window = make_window()
    qtbot.waitUntil(lambda: window.context.unit.is_connected, timeout=10000)
    window.next_button.click()
    window.next_button.click()  # no athlete id yet
    assert window.stack.currentWidget() is window.session_page
    assert window.messages.text == "enter the athlete id"
    assert window.messages.level == "warn"


def test_a_port_that_cannot_be_opened_names_the_path(make_window, qtbot, tmp_path):
    window = make_window(autoconnect=False)
    page = window.connect_page
    page.port.setEditText(str(tmp_path / "ttyUSB9"))
    page.toggle_connection()  # the port opens on a worker thread
    qtbot.waitUntil(lambda: page.state.text() == "not connected", timeout=10000)
    assert not window.context.unit.is_connected
    assert f"cannot open port {tmp_path / 'ttyUSB9'}" in window.messages.text
    window.next_button.click()
    assert window.stack.currentWidget() is page


def test_window_layout_and_last_port_are_remembered_not_profiles(make_window, qtbot):
    from magcal_studio import settings
    window = make_window()
    qtbot.waitUntil(lambda: window.context.unit.is_connected, timeout=10000)
    window.resize(1200, 700)  # fits the offscreen screen's 800 px height (not its width)
    window.close()
    store = settings.settings()
    assert settings.last_port() == "simulated"
    assert store.value("window/geometry") is not None
    assert not [key for key in store.allKeys() if "profile" in key.lower()]
    again = make_window(keep_size=True, autoconnect=False)
    assert again.size().height() == 700
    assert again.connect_page.selected_port() == "simulated"
