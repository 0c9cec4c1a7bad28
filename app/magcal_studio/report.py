"""The session report: one PDF with what a lab files for a calibration session.

Session details, the motion summary, Table 1 with +- 1 sigma, the quality verdicts, Table 2
and the consistency numbers, Figs. 3-5, a 3D snapshot, the profile files and their sha256.
It reads everything from the computed :class:`magcal_studio.tasks.SessionResult` (and a
validation report): nothing is recomputed here. Written with Qt's own PDF writer
(``QTextDocument`` -> ``QPdfWriter``), which works headless on the offscreen platform.

``magcal-studio --report OUT.pdf --recording CAL.csv [--validate VAL.csv]`` computes the
session, writes the profiles beside the report and the report itself, without a window.
"""

from __future__ import annotations

import html
import os
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

from PySide6.QtCore import QMarginsF, Qt, QUrl
from PySide6.QtGui import QImage, QPageLayout, QPageSize, QPdfWriter, QTextDocument

import magcal
from magcal.profile import sha256_of

from . import figures as figs
from . import tasks

PDF_DPI = 300
FIGURE_SIZE = (1100, 1000)
SNAPSHOT_SIZE = (700, 560)


@dataclass
class ReportInputs:
    result: tasks.SessionResult
    validation: object | None = None          # magcal.validation.ValidationReport
    details: dict = field(default_factory=dict)  # athlete, segment, unit id...
    profiles: list[Path] = field(default_factory=list)


# -- pieces of text -------------------------------------------------------------------------
def table_html(header: list[str] | None, rows: list[list[str]], first_left: bool = True) -> str:
    """An HTML table (no header row when ``header`` is None)."""
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header or [])
    body = "".join(
        "<tr>" + "".join(f"<td align='{'left' if (c == 0 and first_left) else 'right'}'>"
                         f"{html.escape(str(v))}</td>" for c, v in enumerate(row)) + "</tr>"
        for row in rows)
    head = f"<tr>{head}</tr>" if header else ""
    return (f"<table border='1' cellspacing='0' cellpadding='3' width='100%'>{head}"
            f"{body}</table>")


def table1_html(result: tasks.SessionResult) -> str:
    """The session's Table 1 (the rows and precision the results page and the CLI show)."""
    methods = list(result.calibrations)
    header = ["parameter"] + [tasks.method_label(m) for m in methods]
    rows = []
    for parameter in result.session.table1():
        texts = parameter.texts()
        rows.append([f"{parameter.symbol} ({parameter.unit})"] + [texts[m] for m in methods])
    return table_html(header, rows)


def verdicts_html(result: tasks.SessionResult) -> str:
    """Each method's checks, as the Quality tab and the command line show them."""
    rows = []
    for outcome in result.session.results.values():
        if outcome.calibration is None:
            rows.append([outcome.info.label, "refused", "fail", outcome.refusal])
            continue
        rows.append([outcome.info.label, "overall", outcome.verdict, ""])
        rows += [["", c["name"], c["verdict"], c["message"]] for c in outcome.checks]
    return table_html(["method", "check", "verdict", "why"], rows)


def motion_html(result: tasks.SessionResult) -> str:
    recording = result.recording
    rows = [["recording", recording.name], ["samples", str(len(recording))],
            ["duration", f"{recording.duration:.1f} s"],
            ["rate", f"{recording.rate_hz:.1f} Hz"]]
    quality = next(iter(result.calibrations.values())).quality if result.calibrations else {}
    if "rotation_deg" in quality:
        rows.append(["rotation about body x / y / z", " / ".join(
            f"{d:.0f}" for d in quality["rotation_deg"]) + " deg"])
    for check in quality.get("checks", []):
        if "field directions" in check.get("name", ""):
            rows.append([check["name"], check.get("message", "")])
    return table_html(None, rows)


def validation_html(report) -> str:
    if report is None:
        return "<p>No validation.</p>"
    parts = [f"<p>{html.escape(report.recording)}: {report.samples} samples, "
             f"{report.moving_samples} moving samples scored, reference "
             f"{html.escape(report.reference or 'none')}.</p>"]
    if report.rows:
        parts.append(table_html(["estimator", "heading RMSE (deg)", "inclination RMSE (deg)",
                             "offset (deg)"],
                            [[r.name, f"{r.heading_rmse_deg:.2f}",
                              f"{r.inclination_rmse_deg:.2f}", f"{r.heading_offset_deg:.1f}"]
                             for r in report.rows]))
    parts.append("<p><b>Reference-free consistency</b></p>")
    parts.append(table_html(["magnetometer input", "|m| spread (%)", "dip mean (deg)",
                         "dip spread (deg)", "still samples"],
                        [[c.name, f"{c.field_norm_spread_pct:.2f}", f"{c.dip_mean_deg:.2f}",
                          f"{c.dip_spread_deg:.2f}", str(c.still_samples)]
                         for c in report.consistency]))
    parts += [f"<p><small>{html.escape(n)}</small></p>" for n in report.notes]
    return "".join(parts)


def profiles_html(paths: list[Path]) -> str:
    if not paths:
        return "<p>No profile saved in this session yet.</p>"
    folders = sorted({str(Path(p).parent) for p in paths})
    where = f"<p>In {html.escape(', '.join(folders))}:</p>"
    # One row per line, not two cells side by side: a long name wrapping in a narrow cell
    # would interleave with the digest in the PDF's text.
    rows = [f"<p><b>{html.escape(Path(p).name)}</b><br/><tt>sha256 "
            f"{sha256_of(p) if Path(p).exists() else '(missing)'}</tt></p>" for p in paths]
    return where + "".join(rows)


def details_html(inputs: ReportInputs) -> str:
    meta = dict(inputs.result.recording.meta)
    details = {**{k: v for k, v in meta.items() if k in ("unit_id", "athlete_id", "segment",
                                                          "model", "mag_unit", "source")},
               **{k: v for k, v in inputs.details.items() if v}}
    rows = [[k.replace("_", " "), str(v)] for k, v in details.items()]
    rows.append(["software", f"magcal {magcal.__version__}"])
    rows.append(["report written", datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")])
    return table_html(None, rows)


# -- pictures -------------------------------------------------------------------------------
def posture_figures(inputs: ReportInputs) -> figs.PostureFigures | None:
    """Figs. 3-5 of the validation trial when there is one, else of the recording."""
    for report in (inputs.validation, inputs.result.report):
        if report is not None and report.rows:
            return figs.from_report(report)
    result = inputs.result
    if result.posture_euler:
        return figs.build(result.recording.name, result.posture_time, result.posture_euler)
    return None


def _render(widget, size) -> QImage:
    """A widget drawn at ``size`` without appearing on the screen."""
    widget.setAttribute(Qt.WidgetAttribute.WA_DontShowOnScreen)
    widget.resize(*size)
    widget.show()
    image = widget.grab().toImage()
    widget.close()
    return image


def figure_image(data: figs.PostureFigures) -> QImage:
    from .widgets.plots import PosturePlot
    plot = PosturePlot()
    plot.show_figures(data)
    plot.for_print()  # the colours are named in the legend line instead
    return _render(plot, FIGURE_SIZE)


def snapshot_image(data: figs.PostureFigures) -> QImage:
    """The painted 3D view (it needs no OpenGL) in the middle of the trial."""
    from .widgets.orientation3d import Body, BoxView
    from .widgets.theme import SERIES_COLOURS
    sample = len(data.time) // 2
    rotations = data.rotations(sample)
    # The fusion estimates only (gyro integration drifts off the picture); the reference
    # shaded when there is one.
    names = [n for n in rotations if n == figs.REFERENCE or n.startswith("fusion")]
    names.sort(key=lambda n: n != figs.REFERENCE)
    bodies = [Body(n, rotations[n], "" if n == figs.REFERENCE else
                   SERIES_COLOURS[data.estimators.index(n) % len(SERIES_COLOURS)])
              for n in names[:6]]
    view = BoxView()
    view.set_bodies(bodies)
    view.set_caption(f"{data.source}, t = {data.time[sample]:.1f} s")
    return _render(view, SNAPSHOT_SIZE)


def legend_html(data: figs.PostureFigures) -> str:
    from .widgets.theme import SERIES_COLOURS
    cells = []
    for name in data.euler:
        colour = "#000000" if name == figs.REFERENCE else \
            SERIES_COLOURS[data.estimators.index(name) % len(SERIES_COLOURS)]
        style = "dashed" if name == figs.REFERENCE else "solid"
        cells.append(f"<span style='color:{colour}'>&#9632;</span> {html.escape(name)}"
                     f"{' (' + style + ')' if style == 'dashed' else ''}")
    return "<p>" + " &nbsp; ".join(cells) + "</p>"


# -- the document ---------------------------------------------------------------------------
def build_document(inputs: ReportInputs) -> QTextDocument:
    document = QTextDocument()
    data = posture_figures(inputs)
    parts = ["<h1>magcal session report</h1>",
             "<h2>Session</h2>", details_html(inputs),
             "<h2>Motion</h2>", motion_html(inputs.result),
             "<h2>Table 1: calibration parameters (\u00b1 1 sigma)</h2>",
             table1_html(inputs.result),
             "<p><small>G: sensitivity, B: offset (raw units), \u03c8 \u03b8 \u03c6: Z-Y-Z "
             "alignment angles; '-' where a method fixes the alignment. Near \u03b8 = 0 only "
             "\u03c8 + \u03c6 is determined.</small></p>",
             "<h2>Quality verdicts</h2>", verdicts_html(inputs.result),
             "<h2>Table 2: validation</h2>",
             validation_html(inputs.validation or inputs.result.report)]
    if data is not None:
        document.addResource(QTextDocument.ResourceType.ImageResource, QUrl("fig:posture"),
                             figure_image(data))
        document.addResource(QTextDocument.ResourceType.ImageResource, QUrl("fig:snapshot"),
                             snapshot_image(data))
        parts += ["<h2>Figs. 3-5: posture against the reference</h2>", legend_html(data),
                  "<p><img src='fig:posture' width='640'></p>",
                  "<h2>3D snapshot</h2>", "<p><img src='fig:snapshot' width='420'></p>"]
    parts += ["<h2>Profiles</h2>", profiles_html(inputs.profiles)]
    document.setHtml("".join(parts))
    return document


def write_report(path: str | Path, inputs: ReportInputs) -> Path:
    """The PDF at ``path``, written to a temporary file first (never half-written)."""
    path = Path(path)
    partial = path.with_name(path.name + ".partial")
    writer = QPdfWriter(str(partial))
    writer.setPageSize(QPageSize(QPageSize.PageSizeId.A4))
    writer.setPageLayout(QPageLayout(QPageSize(QPageSize.PageSizeId.A4),
                                     QPageLayout.Orientation.Portrait,
                                     QMarginsF(15, 15, 15, 15), QPageLayout.Unit.Millimeter))
    writer.setTitle("magcal session report")
    writer.setCreator(f"magcal {magcal.__version__}")
    writer.setResolution(PDF_DPI)
    document = build_document(inputs)
    document.print_(writer)  # lays the document out on the writer's pages
    del writer  # ends the PDF
    os.replace(partial, path)
    return path


# -- headless ---------------------------------------------------------------------------------
def _no_progress(*_):
    return None


def headless_report(out: str | Path, recording: str | Path,
                    validate: str | Path | None = None) -> Path:
    """Compute the session on ``recording`` (and validate on ``validate``), save the
    profiles beside ``out`` and write the report. Raises magcal's errors on bad input."""
    from magcal.profile import write_profile
    out = Path(out)
    result = tasks.compute_session(recording, _no_progress, _no_progress)
    validation = (tasks.validate_recording(validate, result.session, _no_progress,
                                           _no_progress) if validate else None)
    profiles = []
    try:
        for method, cal in result.calibrations.items():
            profiles.append(write_profile(result.session.profile(method),
                                          out.with_name(f"{out.stem}-{cal.method}.json")))
        return write_report(out, ReportInputs(result, validation, profiles=profiles))
    except BaseException:
        for path in profiles:  # a report that failed leaves no profiles behind either
            path.unlink(missing_ok=True)
        raise
