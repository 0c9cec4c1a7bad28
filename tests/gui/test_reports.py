"""Reports a lab files away, read back from the PDF: the summary names the recommended profile
on page 1, nothing is printed under 8 pt, tables fit the text width (numbers unbroken) or
repeat their header on every page they run over, no heading ends a page, the figures are no
wider than the text column; the set report has a section per unit; ``--report`` never writes a
profile the command line would refuse and names a missing folder before computing."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import unicodedata
from pathlib import Path

import numpy as np
import pytest

from magcal_studio import figures
from magcal_studio import report as single
from magcal_studio.unit_set import report as set_report

needs_poppler = pytest.mark.skipif(not (shutil.which("pdftotext") and shutil.which("pdfinfo")),
                                   reason="needs pdftotext and pdfinfo (Debian: poppler-utils)")
#: pdftotext's word box is the font's ascent + descent: 1.15 em for the DejaVu faces Qt
#: embeds here (8 pt type gives 9.22 pt high boxes), so 8 pt is a box of 9.2 pt.
BOX_PER_PT = 1.15
WORD = re.compile(r'<word xMin="([\d.]+)" yMin="([\d.]+)" xMax="([\d.]+)" yMax="([\d.]+)">'
                  r'([^<]*)</word>')


def pages_text(pdf: Path) -> list[str]:
    """The text of each page (NFKC: the fi/ff ligatures as letters)."""
    text = subprocess.run(["pdftotext", "-layout", str(pdf), "-"], capture_output=True,
                          text=True, check=True).stdout
    return [unicodedata.normalize("NFKC", page) for page in text.split("\f")[:-1]]


def smallest_type_pt(pdf: Path) -> float:
    html = subprocess.run(["pdftotext", "-bbox", str(pdf), "-"], capture_output=True,
                          text=True, check=True).stdout
    heights = [float(m[4]) - float(m[2]) for m in WORD.finditer(html)]
    assert heights, "no text in the PDF"
    return min(heights) / BOX_PER_PT


def page_count(pdf: Path) -> int:
    info = subprocess.run(["pdfinfo", str(pdf)], capture_output=True, text=True,
                          check=True).stdout
    return int(re.search(r"Pages:\s+(\d+)", info)[1])


def check_document_layout(document) -> None:
    """What the PDF's text cannot show: tables within the text width with their numbers on
    one line, images no wider than the column, every heading on its next block's page."""
    width = document.pageSize().width()
    layout = document.documentLayout()
    for frame in document.rootFrame().childFrames():
        assert layout.frameBoundingRect(frame).width() <= width + 1
    block = document.begin()
    while block.isValid():
        rect = layout.blockBoundingRect(block)
        assert rect.width() <= width + 1, block.text()[:40]
        if re.fullmatch(r"[-+]?\d[\d.]*( \u00b1 [\d.]+)?", block.text()):
            assert block.layout().lineCount() == 1, f"number {block.text()!r} wraps"
        if block.blockFormat().headingLevel() and block.next().isValid():
            assert single.page_of(document, block) == single.page_of(document, block.next()), \
                f"heading {block.text()!r} alone at a page's foot"
        block = block.next()


# -- the session report -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    from magcal.simulate import SimulationConfig, simulate
    folder = tmp_path_factory.mktemp("reports")
    calibration, _ = simulate(SimulationConfig(duration_s=60.0), seed=3)
    trial, _ = simulate(SimulationConfig(duration_s=30.0, motion="validation"), seed=4)
    return calibration.save(folder / "cal.csv"), trial.save(folder / "val.csv")


@pytest.fixture(scope="module")
def session_report(recordings, tmp_path_factory, qapp):
    calibration, trial = recordings
    out = tmp_path_factory.mktemp("session") / "session.pdf"
    return single.headless_report(out, calibration, trial)


@needs_poppler
def test_session_report_names_the_recommended_profile_first(session_report, recordings):
    pdf, profiles = session_report
    first = " ".join(pages_text(pdf)[0].split())
    assert first.index("Summary") < first.index("Table 1")
    named = re.search(r"Recommended profile: (\S+\.json)", first)
    assert named, first[:600]
    assert named[1] in [p.name for p in profiles]  # a file beside the report, by its name
    from magcal.recording import load_recording
    from magcal.session import Session
    session = Session.open(recordings[0]).run()
    session.validate(load_recording(recordings[1]))  # the trial decides between verdicts
    method = session.recommendation().method
    assert json.loads((pdf.parent / named[1]).read_text())["method"] == \
        session.results[method].info.name


@needs_poppler
def test_session_report_reads_at_8_pt_on_a_sensible_number_of_pages(session_report):
    pdf, _ = session_report
    assert smallest_type_pt(pdf) >= 7.9
    assert 3 <= page_count(pdf) <= 8
    pages = pages_text(pdf)
    assert all(f"page {i} of {len(pages)}" in page for i, page in enumerate(pages, 1))
    text = " ".join(" ".join(pages).split())
    for part in ("Session", "Motion", "Table 1", "\u00b1", "Quality verdicts", "Table 2",
                 "Figs. 3-5", "3D snapshot", "Profiles"):
        assert part in text, part


def test_session_report_layout_keeps_tables_figures_and_headings_in_place(recordings,
                                                                          session_report):
    from magcal_studio import tasks
    calibration, trial = recordings
    result = tasks.calibrated_result(calibration, single._no_progress, single._no_progress)
    validation = tasks.validate_recording(trial, result.session, single._no_progress,
                                          single._no_progress)
    writer = single.pdf_writer(Path(session_report[0]).with_suffix(".check.pdf"), "check")
    document = single.build_document(single.ReportInputs(result, validation), writer)
    check_document_layout(document)
    # Figs. 3-5 are one picture with the legend painted in: the legend cannot leave it.
    images = [b for b in _blocks(document) if b.text() == "\ufffc"]
    assert len(images) == 2


def test_the_3d_snapshot_draws_the_sessions_segment(recordings, qapp):
    """The snapshot shows the segment's body as the results page does, not the plain block."""
    from magcal_studio import tasks
    result = tasks.calibrated_result(recordings[0], single._no_progress, single._no_progress)
    inputs = single.ReportInputs(result, details={"segment": "left thigh"})
    assert single.report_segment(inputs) == "left thigh"
    result.recording.meta["segment"] = "femur_l"  # the recording's name for it comes first
    assert single.report_segment(inputs) == "femur_l"
    document = single.build_document(inputs)
    from PySide6.QtCore import QUrl
    from PySide6.QtGui import QTextDocument
    drawn = document.resource(QTextDocument.ResourceType.ImageResource, QUrl("fig:snapshot"))
    data = single.posture_figures(inputs)
    assert drawn == single.snapshot_image(data, "femur_l")
    assert drawn != single.snapshot_image(data)  # the plain block
    assert single.snapshot_image(data, "pelvis") != drawn


def _blocks(document):
    block = document.begin()
    while block.isValid():
        yield block
        block = block.next()


@needs_poppler
def test_a_long_table_repeats_its_header_on_every_page(tmp_path, qapp):
    rows = [[f"row {i}", f"{1000 * np.sin(i):.3f} \u00b1 0.044", f"{i}"] for i in range(150)]

    def build(writer):
        document = single.new_document(writer)
        document.setHtml("<h2>Long</h2>" + single.table_html(
            ["parameter", "value", "count"], rows))
        return document

    pdf = single.write_pdf(tmp_path / "long.pdf", "long table", build)
    pages = pages_text(pdf)
    assert len(pages) >= 3
    for page in pages:
        assert re.search(r"parameter\s+value\s+count", page), page[:300]
    assert smallest_type_pt(pdf) >= 7.9


def test_yaw_stays_within_the_references_window_when_an_estimate_is_far_off():
    """A real phone trial drew 'fusion, no calibration' up to 400 deg beside a reference
    near its window's edge: every curve stays within half a turn of the reference's mean."""
    from scipy.spatial.transform import Rotation

    from magcal.geometry import euler_deg
    t = np.linspace(0, 60, 3000)
    yaw = 120 + 170 * np.sin(0.2 * t)  # sweeps to both edges of the window around 120
    reference = euler_deg(Rotation.from_euler("ZYX", np.column_stack(
        [yaw, 0 * t, 0 * t]), degrees=True))
    far = euler_deg(Rotation.from_euler("ZYX", np.column_stack(
        [yaw + 165, 0 * t, 0 * t]), degrees=True))
    data = figures.build("trial.csv", t, {figures.REFERENCE: reference, "fusion, no cal": far})
    centre = data.centres[2]
    for name, angles in data.euler.items():
        assert np.nanmax(np.abs(angles[:, 2] - centre)) <= 180 + 1e-6, name


# -- what --report writes -----------------------------------------------------------------------
def _run_studio(args, tmp_path):
    import os
    environment = {**os.environ, "MAGCAL_DATA_DIR": str(tmp_path / "data"),
                   "XDG_CONFIG_HOME": str(tmp_path / "config"), "QT_QPA_PLATFORM": "offscreen"}
    return subprocess.run([sys.executable, "-m", "magcal_studio", *args], env=environment,
                          capture_output=True, text=True, timeout=600)


@needs_poppler
def test_report_of_a_recording_at_rest_writes_no_profile_and_says_why(tmp_path):
    from magcal.simulate import SimulationConfig, simulate
    rest, _ = simulate(SimulationConfig(duration_s=40.0, motion="static"), seed=1)
    recording = rest.save(tmp_path / "rest.csv")
    out = tmp_path / "out" / "rest.pdf"
    out.parent.mkdir()
    done = _run_studio(["--report", str(out), "--recording", str(recording)], tmp_path)
    assert done.returncode == 3, done.stderr
    assert "no profile written" in done.stderr and "Traceback" not in done.stderr
    assert sorted(p.name for p in out.parent.iterdir()) == ["rest.pdf"]  # no profile
    first = " ".join(pages_text(out)[0].split())
    assert "No profile to use" in first
    assert "no profile" in first  # each method's line says why it has none


def test_report_into_a_missing_folder_is_refused_before_computing(tmp_path, monkeypatch,
                                                                  recordings, capsys):
    from magcal_studio import __main__ as studio
    from magcal_studio import tasks

    def never(*_args, **_kw):
        raise AssertionError("computed before checking the report's folder")

    monkeypatch.setattr(tasks, "calibrated_result", never)
    missing = tmp_path / "nowhere"
    args = studio.parse_args(["--report", str(missing / "r.pdf"), "--recording",
                              str(recordings[0])])
    assert studio.run_report(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(missing) in err[0] and "folder" in err[0]
    assert ".json" not in err[0]
    assert not missing.exists()


# -- the set report -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def exported_set(tmp_path_factory):
    """Three units calibrated by the command line's set writer, recordings beside set.json,
    and a trial of the second unit."""
    from magcal.session import UnitJob, calibrate_set
    from magcal.simulate import SimulationConfig, simulate
    folder = tmp_path_factory.mktemp("set")
    jobs = []
    for index, segment in enumerate(("pelvis", "left thigh", "right thigh"), 1):
        recording, _ = simulate(SimulationConfig(duration_s=50.0), seed=10 + index)
        recording.meta.update(unit_id=f"U{index}", segment=segment, athlete_id="A017")
        path = recording.save(folder / f"U{index}.csv")
        jobs.append(UnitJob(path, folder / f"U{index}.json", "refined"))
    calibrate_set(jobs, folder / "set.json")
    trial, _ = simulate(SimulationConfig(duration_s=30.0, motion="validation"), seed=20)
    trial.meta.update(unit_id="U2")
    return folder / "set.json", trial.save(folder / "trial-U2.csv")


@needs_poppler
def test_set_report_from_set_json_has_a_section_per_unit(exported_set, tmp_path):
    set_path, trial = exported_set
    out = tmp_path / "set-report.pdf"
    done = _run_studio(["--report", str(out), "--set", str(set_path), "--validate",
                        str(trial)], tmp_path)
    assert done.returncode == 0, done.stderr
    pages = pages_text(out)
    assert smallest_type_pt(out) >= 7.9
    assert len(pages) >= 4  # the set's pages, then each unit from a new page
    flat = [" ".join(page.split()) for page in pages]
    assert "Summary" in flat[0] and "U1.json" in flat[0] and "athlete A017" in flat[0]
    # OpenSim's body name, the operator's words beside it (as the set window shows them)
    for unit, segment in (("U1", "pelvis"), ("U2", "femur_l (left thigh)"),
                          ("U3", "femur_r (right thigh)")):
        starts = [i for i, page in enumerate(flat) if page.startswith(f"{unit}: {segment}")]
        assert len(starts) == 1, f"{unit} does not open a page of its own"
        section = " ".join(flat[starts[0]:starts[0] + 2])
        assert "Table 1" in section and "Quality verdicts" in section
    assert "U3 femur_r (right thigh)" in flat[0] + flat[1]  # the set's table
    u2 = flat.index(next(p for p in flat if p.startswith("U2:")))
    assert "trial-U2.csv" in " ".join(flat[u2:u2 + 3])  # Table 2 in its unit's section


def test_set_report_document_fits_the_page(exported_set, qapp):
    doc, outcomes, recordings = set_report.filed_outcomes(exported_set[0])
    from magcal_studio import tasks
    results = {}
    for index, path in enumerate(recordings[:1]):
        results[index] = tasks.calibrated_result(path, single._no_progress, single._no_progress)
        outcomes[index].session = results[index].session
    writer = single.pdf_writer(exported_set[0].with_name("check.pdf"), "check")
    document = set_report.build_set_document(outcomes, results, doc, exported_set[0].parent,
                                             "A017", writer)
    check_document_layout(document)


def test_set_report_names_a_missing_recording_in_one_line(exported_set, tmp_path):
    set_path, _ = exported_set
    copy = tmp_path / "set.json"
    copy.write_text(set_path.read_text())  # set.json without its recordings beside it
    done = _run_studio(["--report", str(tmp_path / "r.pdf"), "--set", str(copy)], tmp_path)
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and "U1.csv" in done.stderr, done.stderr
    assert not (tmp_path / "r.pdf").exists()
