"""The set report: one PDF for the whole set: the summary table of all units, the exported
``set.json`` (profile files and their sha256), then one section per unit built from the
single-unit report's pieces (:mod:`magcal_studio.report`: session details, motion, Table 1,
quality verdicts). Posture figures are left to each unit's own report, to keep the set's short.
"""

from __future__ import annotations

import html
from pathlib import Path

from PySide6.QtCore import QMarginsF, QSizeF
from PySide6.QtGui import QPageLayout, QPageSize, QPdfWriter, QTextDocument

import magcal
from magcal.unit_set import UnitOutcome

from .. import report as single
from .. import tasks


def summary_html(outcomes: list[UnitOutcome]) -> str:
    rows = []
    for outcome in outcomes:
        residual = outcome.residual_percent
        rows.append([outcome.member.unit_id, outcome.member.segment_label, outcome.verdict,
                     "-" if residual is None else f"{residual:.2f}",
                     outcome.shown_result.info.label if outcome.method else "-",
                     outcome.cause or "exported"])
    return single.table_html(["unit", "segment", "verdict", "residual (% of field)",
                          "recommended method", "remark"], rows)


def exported_html(doc: dict | None, folder: Path | None) -> str:
    if not doc or folder is None:
        return "<p>The set has not been exported yet.</p>"
    paths = [(folder / e["profile"]).resolve() for e in doc["profiles"] if e["profile"]]
    return (f"<p>set.json in {html.escape(str(folder))}</p>" + single.profiles_html(paths))


def unit_html(outcome: UnitOutcome, result: tasks.SessionResult | None) -> str:
    title = f"<h2>{html.escape(outcome.member.unit_id)}: " \
            f"{html.escape(outcome.member.segment_label)}</h2>"
    if result is None:
        return title + f"<p>Not calibrated: {html.escape(outcome.cause)}</p>"
    inputs = single.ReportInputs(result, details={"unit_id": outcome.member.unit_id,
                                                  "segment": outcome.member.segment_label})
    parts = [title, single.details_html(inputs), "<h3>Motion</h3>", single.motion_html(result)]
    if result.calibrations:
        parts += ["<h3>Table 1 (\u00b1 1 sigma)</h3>", single.table1_html(result)]
    parts += ["<h3>Quality verdicts</h3>", single.verdicts_html(result)]
    return "".join(parts)


def build_set_document(outcomes: list[UnitOutcome], results: dict[int, tasks.SessionResult],
                       exported: dict | None, folder: Path | None,
                       athlete_id: str = "") -> QTextDocument:
    athlete = f" for athlete {html.escape(athlete_id)}" if athlete_id else ""
    parts = [f"<h1>magcal set report{athlete}</h1>",
             f"<p>{len(outcomes)} units, magcal {magcal.__version__}.</p>",
             "<h2>Summary</h2>", summary_html(outcomes),
             "<h2>Exported profiles</h2>", exported_html(exported, folder)]
    parts += [unit_html(o, results.get(i)) for i, o in enumerate(outcomes)]
    document = QTextDocument()
    document.setHtml("".join(parts))
    return document


def write_set_report(path: str | Path, outcomes: list[UnitOutcome],
                     results: dict[int, tasks.SessionResult], exported: dict | None = None,
                     folder: Path | None = None, athlete_id: str = "") -> Path:
    """The PDF at ``path`` (a temporary file first, then renamed: never half-written)."""
    import os

    path = Path(path)
    partial = path.with_name(path.name + ".partial")
    writer = QPdfWriter(str(partial))
    writer.setPageLayout(QPageLayout(QPageSize(QPageSize.PageSizeId.A4),
                                     QPageLayout.Orientation.Portrait,
                                     QMarginsF(15, 15, 15, 15), QPageLayout.Unit.Millimeter))
    writer.setTitle("magcal set report")
    writer.setCreator(f"magcal {magcal.__version__}")
    document = build_set_document(outcomes, results, exported, folder, athlete_id)
    document.setPageSize(QSizeF(writer.width(), writer.height()))
    document.print_(writer)
    del writer  # ends the PDF
    os.replace(partial, path)
    return path
