"""The results a lab reads: Figs. 3-5 data (wrapping, heading error), Table 2 as a sortable,
copyable table, the series list, the 3D scene in both views, the PDF report and the
screenshot drive of the whole wizard."""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import unicodedata

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from magcal.geometry import euler_deg
from magcal_studio import figures

pytestmark = pytest.mark.gui


# -- Figs. 3-5 data ------------------------------------------------------------------------
def _euler(roll, pitch, yaw) -> np.ndarray:
    return euler_deg(Rotation.from_euler("ZYX", np.column_stack([yaw, pitch, roll]),
                                         degrees=True))


def test_roll_near_180_is_drawn_in_one_piece_and_yaw_stays_within_a_turn():
    t = np.linspace(0, 60, 3000)
    roll = 180 + 12 * np.sin(t)              # crosses +-180 every half period
    yaw = 40 * t                             # 2400 deg of turning: 6.7 turns
    reference = _euler(roll, 10 * np.sin(0.5 * t), yaw)
    assert np.ptp(reference[:, 0]) > 300     # the raw angles do saw-tooth
    data = figures.build("trial.csv", t, {figures.REFERENCE: reference})
    wrapped = data.euler[figures.REFERENCE]
    assert np.ptp(wrapped[:, 0]) < 30        # 24 deg of swing, in one piece
    assert abs(abs(np.mean(wrapped[:, 0])) - 180) < 2  # centred on +-180 (one of them)
    assert np.ptp(wrapped[:, 2]) <= 360 + 1e-6  # never unwrapped to thousands of degrees
    t_gaps, y_gaps = figures.gaps_at_wraps(t, wrapped[:, 2])
    assert np.isnan(y_gaps).sum() >= 6       # one gap per turn, no vertical line
    assert np.nanmax(np.abs(np.diff(y_gaps))) < 180


def test_heading_error_over_time_is_the_estimates_heading_difference():
    t = np.linspace(0, 20, 800)
    reference = _euler(30 * np.sin(t), 20 * np.cos(0.7 * t), 90 * np.sin(0.3 * t))
    # The estimate: the reference turned by 5 deg about the world's vertical.
    turned = Rotation.from_euler("z", 5, degrees=True) * Rotation.from_euler(
        "ZYX", reference[:, ::-1], degrees=True)
    data = figures.build("trial.csv", t, {figures.REFERENCE: reference,
                                          "fusion + x": euler_deg(turned)})
    np.testing.assert_allclose(data.heading_error["fusion + x"], 5.0, atol=1e-6)


def test_without_a_reference_each_series_keeps_its_own_heading_window():
    t = np.linspace(0, 10, 500)
    a = _euler(0 * t, 0 * t, 175 + 10 * np.sin(t))   # around the +-180 edge
    b = _euler(0 * t, 0 * t, 10 * np.sin(t))
    data = figures.build("motion.csv", t, {"gyro integration only": b, "fusion + m": a})
    assert not data.has_reference and not data.heading_error
    assert np.ptp(data.euler["fusion + m"][:, 2]) < 25


# -- Table 2 and the posture widget ------------------------------------------------------------
@pytest.fixture(scope="module")
def validation_report():
    from magcal.calibration import calibrate
    from magcal.simulate import SimulationConfig, simulate
    from magcal.validation import validation_table
    calibration, _ = simulate(SimulationConfig(duration_s=60.0), seed=3)
    trial, _ = simulate(SimulationConfig(duration_s=30.0, motion="validation"), seed=4)
    return validation_table(trial, {"method 1": calibrate(calibration, method="1")})


def test_table2_sorts_by_value_and_copies_as_tab_separated_text(qtbot, validation_report):
    from PySide6.QtCore import Qt
    from PySide6.QtGui import QGuiApplication

    from magcal_studio.widgets.tables import ValidationTables
    tables = ValidationTables()
    qtbot.addWidget(tables)
    tables.show_report(validation_report)
    table = tables.table2
    assert table.rowCount() == len(validation_report.rows)
    assert table.cell_texts(0) == [r.name for r in validation_report.rows]  # report order
    table.sortByColumn(1, Qt.SortOrder.AscendingOrder)
    best = min(validation_report.rows, key=lambda r: r.heading_rmse_deg)
    assert table.item(0, 0).text() == best.name
    assert table.item(0, 1).text() == f"{best.heading_rmse_deg:.2f}"
    assert "2 atan(|z/w|)" in table.horizontalHeaderItem(1).toolTip()
    table.selectAll()
    qtbot.keyClick(table, Qt.Key.Key_C, Qt.KeyboardModifier.ControlModifier)
    lines = QGuiApplication.clipboard().text().splitlines()
    assert lines[0].split("\t")[:2] == ["estimator", "heading RMSE (deg)"]
    assert len(lines) == 1 + len(validation_report.rows)
    assert tables.consistency.rowCount() == len(validation_report.consistency)
    assert "BROAD" in tables.footnote.text()


def test_posture_series_can_be_hidden_and_the_error_plot_shows_each_estimator(
        qtbot, validation_report):
    from PySide6.QtCore import Qt

    from magcal_studio.widgets.plots import PosturePlot
    plot = PosturePlot()
    qtbot.addWidget(plot)
    data = figures.from_report(validation_report)
    plot.show_figures(data)
    names = [plot.series.item(i).text() for i in range(plot.series.count())]
    assert names == [figures.REFERENCE] + [r.name for r in validation_report.rows]
    assert len(plot.plots[3].listDataItems()) == len(validation_report.rows)
    item = plot.series.item(names.index("fusion, no calibration"))
    item.setCheckState(Qt.CheckState.Unchecked)
    assert not any(c.isVisible() for c in plot.curves["fusion, no calibration"])
    assert "fusion, no calibration" not in plot.shown()
    with qtbot.waitSignal(plot.cursor_moved):
        plot.cursors[0].setValue(7.5)
    assert all(line.value() == pytest.approx(7.5) for line in plot.cursors)


def _distinct_colours(image) -> int:
    small = image.scaled(96, 96)
    return len({small.pixel(x, y) for x in range(96) for y in range(96)})


def test_painted_3d_view_draws_the_segment_ground_and_outlines(qtbot):
    from magcal_studio.widgets.orientation3d import Body, make_orientation_view
    view = make_orientation_view(force_fallback=True)
    qtbot.addWidget(view)
    view.resize(400, 400)
    empty = view.grab().toImage()
    view.set_bodies([Body("reference", np.eye(3)),
                     Body("fusion + m", Rotation.from_euler("z", 40, degrees=True).as_matrix(),
                          "#d55e00")])
    drawn = view.grab().toImage()
    assert drawn != empty  # the outline changed the picture
    assert _distinct_colours(drawn) > 20


def test_environment_switch_forces_the_painted_view(qtbot, monkeypatch):
    from magcal_studio.widgets.orientation3d import NO_GL_ENV, BoxView, make_orientation_view
    monkeypatch.setenv(NO_GL_ENV, "1")
    view = make_orientation_view()
    qtbot.addWidget(view)
    assert isinstance(view, BoxView)


# -- the report ---------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    from magcal.simulate import SimulationConfig, simulate
    folder = tmp_path_factory.mktemp("report")
    calibration, _ = simulate(SimulationConfig(duration_s=60.0), seed=3)
    trial, _ = simulate(SimulationConfig(duration_s=30.0, motion="validation"), seed=4)
    return calibration.save(folder / "cal.csv"), trial.save(folder / "val.csv")


def _run_studio(args, tmp_path, **env):
    environment = {**os.environ, "MAGCAL_DATA_DIR": str(tmp_path / "data"),
                   "MAGCAL_STUDIO_DATA": str(tmp_path / "data"),
                   "XDG_CONFIG_HOME": str(tmp_path / "config"), **env}
    return subprocess.run([sys.executable, "-m", "magcal_studio", *args], env=environment,
                          capture_output=True, text=True, timeout=600)


def test_headless_report_holds_every_part(tmp_path, recordings):
    if not (shutil.which("pdftotext") and shutil.which("pdfimages")):
        pytest.skip("needs pdftotext and pdfimages (Debian: poppler-utils)")
    calibration, trial = recordings
    out = tmp_path / "session.pdf"
    env = {"QT_QPA_PLATFORM": ""}  # no platform chosen: the report must choose offscreen
    done = _run_studio(["--report", str(out), "--recording", str(calibration),
                        "--validate", str(trial)], tmp_path, DISPLAY="", **env)
    assert done.returncode == 0, done.stderr
    text = unicodedata.normalize("NFKC", subprocess.run(  # NFKC: the fi/ff ligatures
        ["pdftotext", "-layout", str(out), "-"], capture_output=True, text=True,
        check=True).stdout)
    for part in ("Session", "Motion", "Table 1", "\u00b1", "Quality verdicts", "Table 2",
                 "val.csv", "fusion + method 2", "Reference-free consistency", "Figs. 3-5",
                 "3D snapshot", "Profiles"):
        assert part in text, part
    profiles = sorted(tmp_path.glob("session-*.json"))
    assert len(profiles) >= 2
    flat = re.sub(r"\s+", "", text)
    for profile in profiles:
        assert hashlib.sha256(profile.read_bytes()).hexdigest() in flat
    images = subprocess.run(["pdfimages", "-list", str(out)], capture_output=True, text=True,
                            check=True).stdout.splitlines()[2:]
    assert len(images) >= 2  # Figs. 3-5 and the 3D snapshot


def test_report_of_a_missing_recording_is_one_message_and_no_file(tmp_path):
    out = tmp_path / "session.pdf"
    done = _run_studio(["--report", str(out), "--recording", str(tmp_path / "nope.csv")],
                       tmp_path, QT_QPA_PLATFORM="offscreen")
    assert done.returncode == 2
    assert "nope.csv" in done.stderr and "Traceback" not in done.stderr
    assert not list(tmp_path.glob("session*"))


# -- no display ---------------------------------------------------------------------------------
@pytest.mark.parametrize(("display", "said"), [(None, "no display"),
                                               (":9876", "no X server answers")])
def test_no_display_gives_one_message_not_an_abort(tmp_path, display, said):
    env = {k: v for k, v in os.environ.items()
           if k not in ("DISPLAY", "WAYLAND_DISPLAY", "QT_QPA_PLATFORM")}
    if display:
        env["DISPLAY"] = display  # set, but nothing listens there
    done = subprocess.run([sys.executable, "-m", "magcal_studio", "--simulated"], env=env,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stderr
    assert said in done.stderr and "--self-test" in done.stderr


# -- the screenshot drive -----------------------------------------------------------------------
PICTURES = ["connect", "session", "still", "motion", "compute", "results-table1",
            "results-quality", "results-convergence", "results-posture", "results-table2",
            "results-3d", "results-saved", "library"]


def _drive(tmp_path, size: str, platform: str, theme: str = "both"):
    folder = tmp_path / "shots"
    done = _run_studio(["--self-test", "--screenshots", str(folder), "--theme", theme,
                        "--window-size", size, "--time-scale", "10"], tmp_path,
                       QT_QPA_PLATFORM=platform)
    themes = ("light", "dark") if theme == "both" else (theme,)
    summaries = {}
    for name in themes:
        where = folder / name if theme == "both" else folder
        if (where / "screenshots.json").exists():
            summaries[name] = (where, json.loads((where / "screenshots.json").read_text()))
    return done, themes, summaries


def _check_drive(done, themes, summaries, expect_gl: bool):
    assert set(summaries) == set(themes), done.stderr
    for where, summary in summaries.values():
        assert summary["pictures"] == [f"{name}.png" for name in PICTURES]
        assert all((where / f"{name}.png").stat().st_size > 0 for name in PICTURES)
        assert summary["opengl"] == expect_gl
        assert not [p for p in summary["problems"] if "blank" in p or "failed" in p
                    or "timed out" in p]
        assert not summary["problems"], summary["problems"]  # nothing clipped or too wide


# One theme per drive, so that the workers run them side by side: the painted 3D view in the
# light theme at 1280x800 and the dark one at 1366x700 and 1024x640 (where the library dock
# beside the results widened the window); the OpenGL drive below takes both
# themes at 1280x800 in one process (`--theme both`).
@pytest.mark.parametrize(("size", "theme"), [("1280x800", "light"), ("1366x700", "dark"),
                                             ("1024x640", "dark")])
def test_screenshots_of_every_page_offscreen(tmp_path, size, theme):
    _check_drive(*_drive(tmp_path, size, "offscreen", theme), expect_gl=False)


@pytest.mark.gl
def test_screenshots_of_every_page_with_opengl(tmp_path):
    from magcal_studio.widgets.orientation3d import gl_available
    if not os.environ.get("DISPLAY") or not gl_available():
        pytest.skip("no OpenGL here: run under Xvfb")
    _check_drive(*_drive(tmp_path, "1280x800", "xcb"), expect_gl=True)


def test_save_report_from_the_results_page_lists_the_saved_profiles(make_window, qtbot,
                                                                    recordings, tmp_path):
    if not shutil.which("pdftotext"):
        pytest.skip("needs pdftotext (Debian: poppler-utils)")
    calibration, trial = recordings
    window = make_window(autoconnect=False)
    window.open_recording(calibration)
    qtbot.waitUntil(lambda: window.stack.currentWidget() is window.results_page, timeout=60000)
    results = window.results_page
    window.validate_with(trial)
    qtbot.waitUntil(lambda: "val.csv" in results.table2.title.text(), timeout=30000)
    results.confirm_poor = lambda methods: True  # export whatever the verdicts say
    saved = results.save_profiles()
    path = results.save_report(tmp_path / "session.pdf")
    text = unicodedata.normalize("NFKC", subprocess.run(
        ["pdftotext", str(path), "-"], capture_output=True, text=True, check=True).stdout)
    assert "val.csv" in text  # Table 2 and the figures of the validation trial
    flat = re.sub(r"\s+", "", text)  # a long name or digest may wrap in its cell
    for profile in saved:
        assert profile.name in flat
        assert hashlib.sha256(profile.read_bytes()).hexdigest() in flat


# -- the motion page's flow -----------------------------------------------------------------------
def _guidance(duration_s: float, can_calibrate: bool, ready: bool = False):
    from magcal.calibration.quality import N_REGIONS
    from magcal.guidance import Guidance
    fraction = np.ones(3) if ready else np.array([1.0, 0.0, 0.0])
    return Guidance(duration_s, 360 * fraction, fraction, np.zeros(N_REGIONS, dtype=int),
                    30.0 if ready else 5.0, can_calibrate,
                    "" if can_calibrate else "rotation about one axis only (body x)", ready,
                    "Bend and stretch the elbow.")


def test_motion_page_is_calm_early_and_names_the_fault_later(make_window):
    window = make_window(autoconnect=False)
    motion = window.motion_page
    motion.entered()
    motion.show_guidance(_guidance(5.0, can_calibrate=False))
    assert (motion.readiness.text(), motion.readiness.state) == ("keep moving", "idle")
    assert motion.reason.text() == ""
    motion.show_guidance(_guidance(40.0, can_calibrate=False))
    assert (motion.readiness.text(), motion.readiness.state) == ("cannot calibrate yet", "fail")
    assert "rotation about one axis only" in motion.reason.text()
    motion.leaving()


def test_validation_motion_is_titled_so_and_stops_only_when_ready(make_window):
    window = make_window(autoconnect=False)
    motion = window.motion_page
    motion.validation = True
    motion.entered()
    assert motion.heading.text() == "Validation motion"
    assert "validate" in motion.stop_button.text()
    motion.show_guidance(_guidance(26.0, can_calibrate=True))
    assert motion.readiness.text() == "calibratable, keep moving"
    assert not motion.stop_button.isEnabled()  # the badge and the button agree
    motion.show_guidance(_guidance(45.0, can_calibrate=True, ready=True))
    assert motion.stop_button.isEnabled()
    motion.leaving()
    motion.validation = False
    motion.entered()
    assert motion.heading.text() == "Calibration motion" and motion.stop_button.isEnabled()
    motion.leaving()


def test_live_method1_plot_waits_with_a_sentence_not_empty_axes(qtbot):
    from magcal_studio.widgets.plots import LiveEstimatePlot
    plot = LiveEstimatePlot()
    qtbot.addWidget(plot)
    plot.show()
    assert plot.waiting.isVisible() and not plot.layout_widget.isVisible()
    assert [label.text for _, label in plot.legend.items] == ["x", "y", "z"]


def test_replay_and_posture_cursor_follow_each_other(make_window, qtbot, recordings):
    calibration, _ = recordings
    window = make_window(autoconnect=False)
    window.open_recording(calibration)
    qtbot.waitUntil(lambda: window.stack.currentWidget() is window.results_page, timeout=60000)
    results = window.results_page
    assert results.figures.has_reference  # the simulated recording carries one
    results.frame.setValue(results.frame.maximum() // 2)
    seconds = float(results.frame_label.text().split()[0])
    assert results.posture.cursors[0].value() == pytest.approx(seconds, abs=0.05)
    results.posture.cursors[2].setValue(12.0)  # dragged in the yaw plot
    assert float(results.frame_label.text().split()[0]) == pytest.approx(12.0, abs=0.1)
    bodies = results.orientation.bodies
    assert bodies[0].name == figures.REFERENCE  # shaded; the ticked estimators outlined
    assert {b.name for b in bodies[1:]} == set(results.figures.estimators)
    results.posture.set_shown([figures.REFERENCE, "fusion + method 2"])
    assert [b.name for b in results.orientation.bodies] == [figures.REFERENCE,
                                                            "fusion + method 2"]


def test_an_estimate_near_the_window_edge_stays_in_the_window_a_turn_away_at_most():
    """An estimate follows the reference sample by sample, but is drawn within the
    reference's window: beyond its edge it continues from the other edge (a gap there),
    never above it (a real phone trial was drawn up to 400 deg)."""
    t = np.linspace(0, 30, 1500)
    reference = _euler(0 * t, 0 * t, 30 + 170 * np.sin(t))     # up to 200 deg: near the edge
    estimate = reference.copy()
    estimate[:, 2] = reference[:, 2] + 15                      # beyond the edge at the peaks
    data = figures.build("trial.csv", t, {figures.REFERENCE: reference, "fusion + x": estimate})
    drawn = data.euler["fusion + x"][:, 2]
    assert np.nanmax(np.abs(drawn - data.centres[2])) <= 180 + 1e-9
    difference = drawn - data.euler[figures.REFERENCE][:, 2]
    np.testing.assert_allclose(figures.wrap_near(difference, 0.0), 15, atol=1e-9)
    y = figures.gaps_at_wraps(t, drawn)[1]
    assert np.nanmax(np.abs(np.diff(y))) < 180  # a gap at the edge, no vertical line
