"""The set report: one A4 PDF for the whole set, laid out as the session report is
(:mod:`magcal_studio.report`): the summary first (the profile each unit uses, or why it has
none), the set's table, the exported ``set.json`` (profile files and their sha256), then one
section per unit on its own pages built from the session report's pieces (session details,
motion, Table 1, quality verdicts, Table 2 when a trial of that unit was scored). Posture
figures are left to each unit's own report, to keep the set's short.

``magcal-studio --report OUT.pdf --set PROFILES/set.json [--validate TRIAL.csv ...]`` writes it
without a window from an exported set: each unit's recording is found beside ``set.json`` or
in the library's recordings, computed again, and each trial is scored with the unit whose id
its recording names.
"""

from __future__ import annotations

import html
import os
from dataclasses import dataclass
from pathlib import Path

from PySide6.QtGui import QPdfWriter, QTextDocument

import magcal
from magcal.errors import InputError
from magcal.unit_set import UnitOutcome, read_set

from .. import report as single
from .. import tasks
from ..widgets.segment_picture import named_segment

UNNAMED = "-"  # a unit id or segment set.json leaves out


@dataclass(frozen=True)
class FiledUnit:
    """A unit as ``set.json`` names it (the set window's members have more)."""

    unit_id: str
    segment_label: str


def _profile_names(exported: dict | None) -> list[str | None]:
    """Each unit's filed profile as the table names it: file (method)."""
    return [f"{Path(e['profile']).name} ({e.get('method') or '?'})" if e.get("profile")
            else None for e in exported["profiles"]] if exported else []


def summary_html(outcomes: list[UnitOutcome], exported: dict | None = None) -> str:
    """The set's table: one row per unit, its verdict and the profile it uses."""
    names = _profile_names(exported)
    rows = []
    for index, outcome in enumerate(outcomes):
        residual = outcome.residual_percent
        filed = names[index] if index < len(names) else None
        rows.append([outcome.member.unit_id, named_segment(outcome.member.segment_label),
                     outcome.verdict,
                     "-" if residual is None else f"{residual:.2f}",
                     outcome.shown_result.info.label if outcome.method else "-",
                     filed or "-",
                     outcome.cause or ("" if filed else "not exported yet")])
    return single.table_html(["unit", "segment", "verdict", "residual (% of field)",
                              "recommended here", "profile filed", "remark"], rows,
                             left=(1, 4, 5, 6))


def overview_html(outcomes: list[UnitOutcome], exported: dict | None) -> str:
    usable = sum(1 for o in outcomes if not o.cause)
    names = [n for n in _profile_names(exported) if n]
    text = (f"{usable} of {len(outcomes)} units calibrated well enough for a profile; "
            + (f"{len(names)} profiles exported with set.json." if exported else
               "the set has not been exported yet."))
    without = [f"{o.member.unit_id}, {named_segment(o.member.segment_label)}: {o.cause}"
               for o in outcomes if o.cause]
    return (f"<p>{html.escape(text)}</p>" + "".join(
        f"<p><b>No profile for</b> {html.escape(line)}</p>" for line in without))


def exported_html(doc: dict | None, folder: Path | None) -> str:
    if not doc or folder is None:
        return "<p>The set has not been exported yet.</p>"
    paths = [(folder / e["profile"]).resolve() for e in doc["profiles"] if e["profile"]]
    return (f"<p>set.json in {html.escape(str(folder))}</p>" + single.profiles_html(paths))


def unit_html(outcome: UnitOutcome, result: tasks.SessionResult | None) -> str:
    """One unit's section, starting on a new page."""
    title = (f"<h2 class='newpage'>{html.escape(outcome.member.unit_id)}: "
             f"{html.escape(named_segment(outcome.member.segment_label))}</h2>")
    if result is None:
        return title + f"<p>Not calibrated: {html.escape(outcome.cause)}</p>"
    inputs = single.ReportInputs(result, details={
        "unit_id": outcome.member.unit_id,
        "segment": named_segment(outcome.member.segment_label)})
    method = outcome.method
    use = (f"Recommended: {tasks.method_label(method)}" if method else "No profile") + \
        f" ({result.session.recommendation().reason})"
    parts = [title, f"<p>{html.escape(use)}</p>", single.details_html(inputs),
             "<h3>Motion</h3>", single.motion_html(result)]
    if result.calibrations:
        parts += ["<h3>Table 1 (\u00b1 1 sigma)</h3>", single.table1_html(result)]
    parts += ["<h3>Quality verdicts</h3>", single.verdicts_html(result)]
    if result.session.validation is not None:
        parts += ["<h3>Table 2: validation</h3>",
                  single.validation_html(result.session.validation)]
    return "".join(parts)


def build_set_document(outcomes: list[UnitOutcome], results: dict[int, tasks.SessionResult],
                       exported: dict | None, folder: Path | None, athlete_id: str = "",
                       writer: QPdfWriter | None = None) -> QTextDocument:
    document = single.new_document(writer or single.pdf_writer(os.devnull, "set"))
    athlete = f" for athlete {html.escape(athlete_id)}" if athlete_id else ""
    parts = [f"<h1>magcal set report{athlete}</h1>",
             f"<p class='subtitle'>{len(outcomes)} units, magcal {magcal.__version__}</p>",
             "<h2>Summary</h2>", overview_html(outcomes, exported),
             "<h2>The set</h2>", summary_html(outcomes, exported),
             "<h2>Exported profiles</h2>", exported_html(exported, folder)]
    parts += [unit_html(o, results.get(i)) for i, o in enumerate(outcomes)]
    document.setHtml("".join(parts))
    single.keep_headings_with_next(document)
    return document


def write_set_report(path: str | Path, outcomes: list[UnitOutcome],
                     results: dict[int, tasks.SessionResult], exported: dict | None = None,
                     folder: Path | None = None, athlete_id: str = "") -> Path:
    """The PDF at ``path`` (a temporary file first, then renamed: never half-written)."""
    return single.write_pdf(path, "magcal set report", lambda writer: build_set_document(
        outcomes, results, exported, folder, athlete_id, writer))


# -- headless -------------------------------------------------------------------------------
def find_recording(name: str, folder: Path) -> Path | None:
    """A unit's recording: beside set.json, else anywhere in the library's recordings."""
    from magcal.library import recordings_dir
    beside = folder / name
    if beside.is_file():
        return beside
    return next(iter(sorted(recordings_dir().rglob(name))), None)


def filed_outcomes(set_path: Path) -> tuple[dict, list[UnitOutcome], list[Path | None]]:
    """The set's units from ``set.json`` with their recordings (InputError, one line, when a
    unit's recording cannot be found: nothing is computed then)."""
    if not set_path.is_file():
        raise InputError(f"the profile set {set_path} does not exist: check the path")
    try:
        doc = read_set(set_path)
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read the profile set {set_path} ({exc}): give the set.json "
                         "that magcal calibrate or the set window wrote") from None
    outcomes, recordings = [], []
    for entry in doc.get("profiles", []):
        member = FiledUnit(str(entry.get("unit_id") or UNNAMED),
                           str(entry.get("segment") or UNNAMED))
        name = entry.get("recording") or ""
        path = find_recording(Path(name).name, set_path.parent) if name else None
        if name and path is None:
            raise InputError(f"the recording {name} of unit {member.unit_id} is neither beside "
                             f"{set_path} nor in the library's recordings: copy it beside "
                             "set.json")
        outcomes.append(UnitOutcome(member, path, refusal="" if path else
                                    (entry.get("refused") or "nothing was recorded")))
        recordings.append(path)
    return doc, outcomes, recordings


def pair_trials(trials: list[Path], outcomes: list[UnitOutcome]):
    """Each trial recording with the index of the unit its metadata names."""
    from magcal.recording import load_recording
    ids = [o.member.unit_id for o in outcomes]
    for trial in trials:
        recording = load_recording(trial)
        unit = str(recording.meta.get("unit_id") or "")
        if unit not in ids:
            if len(ids) != 1:
                raise InputError(f"the trial {Path(trial).name} names unit {unit or '(none)'}, "
                                 f"which is not in the set ({', '.join(ids)}): give trials of "
                                 "the set's units")
            unit = ids[0]
        yield ids.index(unit), recording


def headless_set_report(out: str | Path, set_path: str | Path,
                        trials: list[str | Path] = ()) -> Path:
    """The set report of an exported ``set.json`` (every unit computed again from its
    recording; each trial scored with its unit's calibrations)."""
    out = single.check_report_path(out)
    set_path = Path(set_path)
    doc, outcomes, recordings = filed_outcomes(set_path)
    results = {}
    for index, path in enumerate(recordings):
        if path is None:
            continue
        member = outcomes[index].member
        filed = {"unit_id": member.unit_id, "segment": member.segment_label}
        result = tasks.calibrated_result(path, single._no_progress, single._no_progress,
                                         {k: v for k, v in filed.items() if v != UNNAMED})
        outcomes[index].session, results[index] = result.session, result
    for index, recording in pair_trials([Path(t) for t in trials], outcomes):
        if index in results and results[index].calibrations:
            results[index].session.validate(recording)
    athlete = (doc.get("subject") or {}).get("athlete_id") or ""
    return write_set_report(out, outcomes, results, doc, set_path.parent.resolve(), athlete)
