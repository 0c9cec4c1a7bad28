"""The session report: one A4 PDF with what a lab files for a calibration session.

First the summary (which profile to use and why, or why none was written), then the session
details, the motion, Table 1 with +- 1 sigma, the quality verdicts, Table 2 and the
consistency numbers, Figs. 3-5 with their legend, a 3D snapshot, the profile files and their
sha256. It reads everything from the computed :class:`magcal_studio.tasks.SessionResult`
(and a validation report): nothing is recomputed here.

Laid out with Qt's rich text on the PDF writer itself (``QTextDocument`` on a ``QPdfWriter``
at :data:`PDF_DPI`, which works headless on the offscreen platform), so that type keeps its
point size: nothing is smaller than :data:`SMALL_PT`. Tables span the text width, numbers
never wrap inside a cell, a table that runs over a page repeats its header row, a heading is
never left alone at a page's foot, and the figures are drawn at the text column's width with
their legend inside the picture (a legend cannot fall on another page).

``magcal-studio --report OUT.pdf --recording CAL.csv [--validate VAL.csv]`` computes the
session, writes the profiles the command line would write beside the report and the report
itself, without a window (the set's report: :mod:`magcal_studio.unit_set.report`).
"""

from __future__ import annotations

import html
import os
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

from PySide6.QtCore import QMarginsF, QPointF, QRectF, QSizeF, Qt, QUrl
from PySide6.QtGui import (
    QAbstractTextDocumentLayout,
    QColor,
    QFont,
    QFontMetricsF,
    QGuiApplication,
    QImage,
    QPageLayout,
    QPageSize,
    QPainter,
    QPdfWriter,
    QPen,
    QTextBlockFormat,
    QTextCursor,
    QTextDocument,
)

import magcal
from magcal.outputs import check_writable
from magcal.profile import sha256_of
from magcal.session import refusal_of

from . import figures as figs
from . import tasks

PDF_DPI = 300
MARGINS_MM = QMarginsF(18, 15, 18, 12)   # left, top, right, bottom
FOOTER_MM = 8                             # below the text: the page number
BODY_PT, TABLE_PT, SMALL_PT = 9.5, 8.5, 8.0  # SMALL_PT: the smallest type in a report
#: The figures are drawn at this many pixels across and printed at the text column's width
#: (174 mm, 493 pt): a pixel is 0.68 pt, so the 13 px type in them prints at 8.9 pt.
FIGURE_WIDTH_PX = 720
FIGURE_FONT_PX = 13
FIGURE_SCALE = 3  # device pixels per figure pixel (crisp at 300 dpi)
SNAPSHOT_SIZE = (420, 330)
SNAPSHOT_WIDTH = 0.62  # of the text column
STYLE = f"""
body {{ font-size: {BODY_PT}pt; }}
h1 {{ font-size: 17pt; margin-bottom: 2pt; }}
h2 {{ font-size: 12.5pt; margin-top: 12pt; margin-bottom: 4pt; }}
h3 {{ font-size: 10.5pt; margin-top: 8pt; margin-bottom: 3pt; }}
table {{ margin-top: 2pt; margin-bottom: 4pt; }}
td, th {{ font-size: {TABLE_PT}pt; }}
th {{ background-color: #e8e8e8; }}
.note {{ font-size: {SMALL_PT}pt; color: #333333; }}
.number {{ white-space: nowrap; }}
.subtitle {{ font-size: {BODY_PT}pt; color: #333333; }}
.newpage {{ page-break-before: always; }}
"""


@dataclass
class ReportInputs:
    result: tasks.SessionResult
    validation: object | None = None          # magcal.validation.ValidationReport
    details: dict = field(default_factory=dict)  # athlete, segment, unit id...
    profiles: list[Path] = field(default_factory=list)
    #: Why a method has no profile beside the report (method id -> reason); the headless
    #: report fills it with the command line's refusals.
    withheld: dict[str, str] = field(default_factory=dict)


# -- pieces of text -------------------------------------------------------------------------
def _cell(value, left: bool) -> str:
    """A cell: text on the left wraps; numbers on the right never break inside."""
    text = html.escape(str(value))
    return f"<td align='left'>{text}</td>" if left else \
        f"<td align='right' class='number'>{text}</td>"


def table_html(header: list[str] | None, rows: list[list[str]], first_left: bool = True,
               left: tuple[int, ...] = ()) -> str:
    """An HTML table the text width wide; its header row (``None``: none) repeats on every
    page the table runs over. Columns in ``left`` (and the first, with ``first_left``) hold
    text that may wrap; the others numbers, kept on one line."""
    wraps = set(left) | ({0} if first_left else set())
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header or [])
    body = "".join("<tr>" + "".join(_cell(v, c in wraps) for c, v in enumerate(row)) + "</tr>"
                   for row in rows)
    head = f"<thead><tr>{head}</tr></thead>" if header else ""
    return (f"<table border='1' cellspacing='0' cellpadding='3' width='100%'>{head}"
            f"<tbody>{body}</tbody></table>")


def note_html(text: str) -> str:
    return f"<p class='note'>{html.escape(text)}</p>"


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
    return table_html(["method", "check", "verdict", "why"], rows, left=(1, 3))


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
    return table_html(None, rows, left=(1,))


def validation_html(report) -> str:
    if report is None:
        return "<p>No validation recording was scored in this session.</p>"
    parts = [f"<p>{html.escape(report.recording)}: {report.samples} samples, "
             f"{report.moving_samples} moving samples scored, reference "
             f"{html.escape(report.reference or 'none')}.</p>"]
    if report.rows:
        parts.append(table_html(["estimator", "heading RMSE (deg)", "inclination RMSE (deg)",
                                 "heading offset (deg)"],
                                [[r.name, f"{r.heading_rmse_deg:.2f}",
                                  f"{r.inclination_rmse_deg:.2f}",
                                  f"{r.heading_offset_deg:.1f}"] for r in report.rows]))
    parts.append("<h3>Reference-free consistency</h3>")
    parts.append(table_html(["magnetometer input", "|m| spread (%)", "dip mean (deg)",
                             "dip spread (deg)", "still samples"],
                            [[c.name, f"{c.field_norm_spread_pct:.2f}", f"{c.dip_mean_deg:.2f}",
                              f"{c.dip_spread_deg:.2f}", str(c.still_samples)]
                             for c in report.consistency]))
    parts += [note_html(n) for n in report.notes]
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
    return table_html(None, rows, left=(1,))


def profile_method(path: Path) -> str | None:
    """The method id a saved profile holds (None when it cannot be read)."""
    import json
    try:
        return tasks.method_info(json.loads(Path(path).read_text())["method"]).id
    except (OSError, ValueError, KeyError, TypeError):
        return None


def recommended_profile(inputs: ReportInputs) -> tuple[str | None, Path | None, str]:
    """The recommended method, its profile file among the saved ones, and the reason."""
    recommendation = inputs.result.session.recommendation()
    saved = {profile_method(p): Path(p) for p in inputs.profiles}
    return recommendation.method, saved.get(recommendation.method), recommendation.reason


def summary_html(inputs: ReportInputs) -> str:
    """What a reader needs first: the profile to use (or why there is none), each method's
    verdict in one line, the validation's heading error of the recommended method."""
    method, path, reason = recommended_profile(inputs)
    result = inputs.result
    if method is None:
        use = f"<p><b>No profile to use:</b> {html.escape(reason)}.</p>"
    elif path is None:
        use = (f"<p><b>Recommended: {html.escape(tasks.method_label(method))}</b>: "
               f"{html.escape(reason)}. Its profile is not saved yet.</p>")
    else:
        use = (f"<p><b>Recommended profile: {html.escape(path.name)}</b> "
               f"({html.escape(reason)}).</p>")
    rows = []
    for outcome in result.session.results.values():
        withheld = inputs.withheld.get(outcome.info.id, "")
        why = outcome.refusal or withheld or next(
            (c["message"] for c in outcome.checks if c["verdict"] != "pass"), "")
        saved = "no profile" if outcome.calibration is None or withheld else "profile"
        rows.append([outcome.info.label, outcome.verdict, saved, why])
    return use + table_html(["method", "verdict", "written", "remark"], rows, left=(2, 3))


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


def _render(widget, size: tuple[int, int], top: int = 0) -> QImage:
    """A widget drawn at ``size`` (figure pixels, :data:`FIGURE_SCALE` device pixels each)
    below a ``top`` strip left white, without appearing on the screen."""
    widget.setAttribute(Qt.WidgetAttribute.WA_DontShowOnScreen)
    widget.resize(*size)
    widget.show()
    image = QImage(size[0] * FIGURE_SCALE, (size[1] + top) * FIGURE_SCALE,
                   QImage.Format.Format_RGB32)
    image.fill(Qt.GlobalColor.white)
    painter = QPainter(image)
    painter.scale(FIGURE_SCALE, FIGURE_SCALE)
    widget.render(painter, QPointF(0, top).toPoint())
    painter.end()
    widget.close()
    return image


def series_colour(data: figs.PostureFigures, name: str) -> str:
    from .widgets.theme import SERIES_COLOURS
    return "#000000" if name == figs.REFERENCE else \
        SERIES_COLOURS[data.estimators.index(name) % len(SERIES_COLOURS)]


def legend_rows(data: figs.PostureFigures, font: QFont, width: float) -> list[list[str]]:
    """The series names flowed into rows of at most ``width`` figure pixels."""
    metrics = QFontMetricsF(font)
    rows, used = [[]], 0.0
    for name in data.euler:
        needed = 34 + metrics.horizontalAdvance(name) + 18
        if rows[-1] and used + needed > width:
            rows.append([])
            used = 0.0
        rows[-1].append(name)
        used += needed
    return rows


def paint_legend(image: QImage, data: figs.PostureFigures, font: QFont,
                 rows: list[list[str]]) -> None:
    """Each series' line style and name, in the strip above the plots."""
    painter = QPainter(image)
    painter.setRenderHint(QPainter.RenderHint.Antialiasing)
    painter.scale(FIGURE_SCALE, FIGURE_SCALE)
    painter.setFont(font)
    metrics = QFontMetricsF(font)
    line = metrics.height() * 1.3
    for row_index, names in enumerate(rows):
        x, y = 8.0, 6 + line * (row_index + 0.5)
        for name in names:
            reference = name == figs.REFERENCE
            painter.setPen(QPen(QColor(series_colour(data, name)), 2.5,
                                Qt.PenStyle.DashLine if reference else Qt.PenStyle.SolidLine))
            painter.drawLine(QPointF(x, y), QPointF(x + 26, y))
            painter.setPen(Qt.GlobalColor.black)
            painter.drawText(QPointF(x + 32, y + metrics.ascent() / 2 - 1), name)
            x += 34 + metrics.horizontalAdvance(name) + 18
    painter.end()


def figure_image(data: figs.PostureFigures) -> QImage:
    """Figs. 3-5 at the text column's width, the legend painted above the plots."""
    from .widgets.plots import PosturePlot
    plot = PosturePlot()
    plot.show_figures(data)
    plot.for_print(FIGURE_FONT_PX)
    font = QFont(plot.font())
    font.setPixelSize(FIGURE_FONT_PX)
    rows = legend_rows(data, font, FIGURE_WIDTH_PX - 16)
    top = int(12 + QFontMetricsF(font).height() * 1.3 * len(rows))
    height = 820 if data.has_reference else 640
    image = _render(plot, (FIGURE_WIDTH_PX, height), top)
    paint_legend(image, data, font, rows)
    return image


def report_segment(inputs: ReportInputs) -> str:
    """The segment the unit was on: the recording's name for it ("femur_l"), else the
    operator's (any name :func:`~.widgets.orientation3d.segment_shape` reads)."""
    return str(inputs.result.recording.meta.get("segment") or inputs.details.get("segment")
               or "")


def snapshot_image(data: figs.PostureFigures, segment: str = "") -> QImage:
    """The painted 3D view (it needs no OpenGL) in the middle of the trial, drawing the
    ``segment``'s body as the results page does (a plain block for a name it does not know)."""
    from .widgets.orientation3d import Body, BoxView
    sample = len(data.time) // 2
    rotations = data.rotations(sample)
    # The fusion estimates only (gyro integration drifts off the picture); the reference
    # shaded when there is one.
    names = [n for n in rotations if n == figs.REFERENCE or n.startswith("fusion")]
    names.sort(key=lambda n: n != figs.REFERENCE)
    bodies = [Body(n, rotations[n], "" if n == figs.REFERENCE else series_colour(data, n))
              for n in names[:6]]
    view = BoxView()
    view.set_segment(segment)
    view.set_bodies(bodies)
    return _render(view, SNAPSHOT_SIZE)


def image_html(document: QTextDocument, name: str, image: QImage, width: float) -> str:
    """An image ``width`` device pixels wide (its height keeps the aspect). Qt reads an
    image's size in screen pixels and scales it by the writer's resolution over the
    screen's: the attributes are given in those."""
    document.addResource(QTextDocument.ResourceType.ImageResource, QUrl(name), image)
    device = document.documentLayout().paintDevice()
    screen = QGuiApplication.primaryScreen()
    width *= (screen.logicalDotsPerInchY() if screen else 96.0) / device.logicalDpiY()
    height = width * image.height() / image.width()
    return f"<p align='center'><img src='{name}' width='{width:.0f}' height='{height:.0f}'></p>"


def figures_html(document: QTextDocument, data: figs.PostureFigures, width: float,
                 segment: str = "") -> str:
    what = ("against the reference; roll and yaw drawn within half a turn of the reference's "
            "mean, each estimate's constant heading offset removed" if data.has_reference else
            "(no reference in this recording: no heading error)")
    snapshot_names = ", ".join(n for n in data.rotations(len(data.time) // 2)
                               if n == figs.REFERENCE or n.startswith("fusion"))
    return "".join([
        "<h2>Figs. 3-5: posture</h2>",
        image_html(document, "fig:posture", figure_image(data), width),
        note_html(f"{data.source}: roll, pitch and yaw of every estimator {what}. The "
                  "reference is dashed."),
        "<h2>3D snapshot</h2>",
        image_html(document, "fig:snapshot", snapshot_image(data, segment),
                   width * SNAPSHOT_WIDTH),
        note_html(f"{data.source} at t = {data.time[len(data.time) // 2]:.1f} s: the "
                  f"reference shaded, the fusion estimates outlined in their colours "
                  f"({snapshot_names}); sensor axes x red, y green, z blue.")])


# -- the document ---------------------------------------------------------------------------
def build_document(inputs: ReportInputs, writer: QPdfWriter | None = None) -> QTextDocument:
    """The session report laid out on ``writer``'s pages (a fresh A4 writer when None)."""
    document = new_document(writer or pdf_writer(os.devnull, "magcal session report"))
    data = posture_figures(inputs)
    recording = inputs.result.recording
    parts = ["<h1>magcal session report</h1>",
             f"<p class='subtitle'>{html.escape(recording.name)}, "
             f"{recording.duration:.0f} s at {recording.rate_hz:.0f} Hz</p>",
             "<h2>Summary</h2>", summary_html(inputs),
             "<h2>Session</h2>", details_html(inputs),
             "<h2>Motion</h2>", motion_html(inputs.result)]
    if inputs.result.calibrations:
        parts += ["<h2>Table 1: calibration parameters (\u00b1 1 sigma)</h2>",
                  table1_html(inputs.result),
                  note_html("G: sensitivity, B: offset (raw units), \u03c8 \u03b8 \u03c6: Z-Y-Z "
                            "alignment angles; '-' where a method fixes the alignment. Near "
                            "\u03b8 = 0 only \u03c8 + \u03c6 is determined.")]
    parts += ["<h2>Quality verdicts</h2>", verdicts_html(inputs.result),
              "<h2>Table 2: validation</h2>",
              validation_html(inputs.validation or inputs.result.report)]
    if data is not None:
        parts.append(figures_html(document, data, document.pageSize().width(),
                                  report_segment(inputs)))
    parts += ["<h2>Profiles</h2>", profiles_html(inputs.profiles)]
    document.setHtml("".join(parts))
    keep_headings_with_next(document)
    return document


def pdf_writer(path: str | Path, title: str) -> QPdfWriter:
    writer = QPdfWriter(str(path))
    writer.setPageLayout(QPageLayout(QPageSize(QPageSize.PageSizeId.A4),
                                     QPageLayout.Orientation.Portrait, MARGINS_MM,
                                     QPageLayout.Unit.Millimeter))
    writer.setResolution(PDF_DPI)
    writer.setTitle(title)
    writer.setCreator(f"magcal {magcal.__version__}")
    return writer


def footer_px(writer: QPdfWriter) -> float:
    return FOOTER_MM / 25.4 * writer.resolution()


def new_document(writer: QPdfWriter) -> QTextDocument:
    """An empty document laid out in ``writer``'s units (so points stay points), its pages
    the writer's text area above the footer."""
    document = QTextDocument()
    document.documentLayout().setPaintDevice(writer)
    document.setDocumentMargin(0)
    font = QFont(document.defaultFont())
    font.setPointSizeF(BODY_PT)
    document.setDefaultFont(font)
    document.setDefaultStyleSheet(STYLE)
    document.setPageSize(QSizeF(writer.width(), writer.height() - footer_px(writer)))
    return document


def first_line_top(document: QTextDocument, block) -> float:
    """Where a block's first line is drawn (the layout moves a line that does not fit on a
    page to the next one, within its block)."""
    top = document.documentLayout().blockBoundingRect(block).top()
    text = block.layout()
    if text.lineCount():
        top += text.lineAt(0).y()  # relative to the block's top
    return top


def page_of(document: QTextDocument, block) -> int:
    """The page (from 0) a block's first line is on (a line moved to a page's top lands a
    fraction of a pixel above it)."""
    return int((first_line_top(document, block) + 1.0) // document.pageSize().height())


def keep_headings_with_next(document: QTextDocument) -> None:
    """Move a heading whose next block starts on a later page to that page (a heading never
    ends a page)."""
    moved = True
    while moved:
        moved = False
        block = document.begin()
        while block.isValid() and block.next().isValid():
            following = block.next()
            if (block.blockFormat().headingLevel() and block.text() and
                    page_of(document, block) != page_of(document, following)):
                page_break = QTextBlockFormat()
                page_break.setPageBreakPolicy(QTextBlockFormat.PageBreakFlag.PageBreak_AlwaysBefore)
                QTextCursor(block).mergeBlockFormat(page_break)
                # The layout moves the blocks after a new page break lazily: lay the whole
                # document out again, so that the next look, the drawing and the page count
                # see where everything ended up.
                document.markContentsDirty(0, document.characterCount())
                moved = True
                break
            block = following


def print_document(document: QTextDocument, writer: QPdfWriter, footer: str) -> None:
    """Each page of ``document`` on ``writer``, with ``footer`` and 'page n of m' below."""
    page = document.pageSize()
    painter = QPainter(writer)
    font = QFont(document.defaultFont())
    font.setPointSizeF(SMALL_PT)
    count = document.pageCount()
    for index in range(count):
        if index:
            writer.newPage()
        painter.save()
        painter.translate(0, -index * page.height())
        context = QAbstractTextDocumentLayout.PaintContext()
        context.clip = QRectF(0, index * page.height(), page.width(), page.height())
        painter.setClipRect(context.clip)
        document.documentLayout().draw(painter, context)
        painter.restore()
        painter.setFont(font)
        painter.setPen(QColor("#333333"))
        strip = QRectF(0, page.height(), page.width(), footer_px(writer))
        painter.drawText(strip, Qt.AlignmentFlag.AlignBottom | Qt.AlignmentFlag.AlignLeft,
                         footer)
        painter.drawText(strip, Qt.AlignmentFlag.AlignBottom | Qt.AlignmentFlag.AlignRight,
                         f"page {index + 1} of {count}")
    painter.end()


def write_pdf(path: str | Path, title: str, build) -> Path:
    """``build(writer)`` -> the document, printed to ``path`` through a temporary file (never
    half-written)."""
    path = Path(path)
    partial = path.with_name(path.name + ".partial")
    writer = pdf_writer(partial, title)
    try:
        document = build(writer)
        print_document(document, writer, f"{title}, magcal {magcal.__version__}")
        del writer  # ends the PDF
        os.replace(partial, path)
    finally:
        partial.unlink(missing_ok=True)
    return path


def write_report(path: str | Path, inputs: ReportInputs) -> Path:
    """The session report PDF at ``path``."""
    return write_pdf(path, "magcal session report",
                     lambda writer: build_document(inputs, writer))


# -- headless ---------------------------------------------------------------------------------
def _no_progress(*_):
    return None


def check_report_path(out: str | Path) -> Path:
    """The report's path, or InputError (one line naming the folder) before any work."""
    return check_writable(Path(out), "report")


def headless_report(out: str | Path, recording: str | Path,
                    validate: str | Path | None = None) -> tuple[Path, list[Path]]:
    """Compute the session on ``recording`` (and validate on ``validate``), save beside
    ``out`` the profiles the command line would write (no refused or ``fail`` one: the
    report says why) and write the report. Returns the report and the profiles."""
    from magcal.profile import write_profile
    out = check_report_path(out)
    result = tasks.calibrated_result(recording, _no_progress, _no_progress)
    validation = (tasks.validate_recording(validate, result.session, _no_progress,
                                           _no_progress) if validate and result.calibrations
                  else None)
    withheld = {m: refusal_of(r) for m, r in result.session.results.items() if refusal_of(r)}
    profiles = []
    try:
        for method, cal in result.calibrations.items():
            if method not in withheld:
                profiles.append(write_profile(result.session.profile(method),
                                              out.with_name(f"{out.stem}-{cal.method}.json")))
        report = write_report(out, ReportInputs(result, validation, profiles=profiles,
                                                withheld=withheld))
    except BaseException:
        for path in profiles:  # a report that failed leaves no profiles behind either
            path.unlink(missing_ok=True)
        raise
    return report, profiles
