"""The calibration session: the one service behind the command line and the app.

A :class:`Session` holds one recording and what is known about it (its metadata lines,
CONTRACTS.md 2, overridden only by what the operator or the command line says), runs the
chosen methods once (sharing the motion check and the ellipsoid start), grades each result by
the one set of quality rules (:mod:`magcal.calibration.verdict`), gives the paper's Table 1
rows, recommends a calibration, builds the profiles, and runs posture and Table 2.

Both front ends are views over this module: what one shows or writes, the other does too.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .calibration import (
    METHOD_IDS,
    Calibration,
    KondoSettings,
    Preparation,
    RefinedSettings,
    calibrate,
    method_info,
    prepare,
)
from .calibration.methods import MethodInfo
from .errors import CalibrationRefused
from .profile import build_profile
from .recording import Recording, load_recording
from .sensors import SensorDescription

SENSOR_KEYS = ("unit_id", "model", "mag_unit")
SUBJECT_KEYS = ("athlete_id", "segment", "side")
VERDICT_RANK = {"pass": 0, "warn": 1, "fail": 2}
#: When verdicts tie and no validation decides: the richer model first (METHOD.md).
PREFERENCE = ("refined", "2", "1", "ellipsoid")

Progress = Callable[[int, str], None]


def _quiet(*_args) -> None:
    return None


def session_fields(meta: dict, overrides: dict | None = None) -> tuple[dict, dict]:
    """The profile's ``sensor`` and ``subject`` from metadata lines and overrides: a value
    the operator gives wins; a field nothing states is left out (CONTRACTS.md 2)."""
    known = {k: str(v) for k, v in meta.items() if str(v or "").strip()}
    known.update({k: str(v) for k, v in (overrides or {}).items() if str(v or "").strip()})
    return ({k: known[k] for k in SENSOR_KEYS if k in known},
            {k: known[k] for k in SUBJECT_KEYS if k in known})


@dataclass
class MethodResult:
    """One method's outcome: a graded calibration, or the refusal with its cause."""

    info: MethodInfo
    calibration: Calibration | None = None
    refusal: str = ""
    cause: str = ""
    elapsed_s: float = 0.0

    @property
    def verdict(self) -> str:
        """``pass``, ``warn``, ``fail`` (CONTRACTS.md 3) or ``refused``."""
        return self.calibration.quality["verdict"] if self.calibration else "refused"

    @property
    def checks(self) -> list[dict]:
        return self.calibration.quality["checks"] if self.calibration else []

    @property
    def failed_checks(self) -> list[dict]:
        return [c for c in self.checks if c["verdict"] == "fail"]


@dataclass(frozen=True)
class Recommendation:
    method: str | None  # method id, None when nothing can be recommended
    reason: str


@dataclass
class Cell:
    value: float
    sigma: float | None = None


@dataclass
class Table1Row:
    """One parameter row of the paper's Table 1; ``cells`` by method id, None where the
    method does not estimate the parameter (fixed by its model)."""

    key: str
    label: str   # plain text (command line, files): "psi"
    symbol: str  # for display: "\u03c8"
    unit: str
    cells: dict[str, Cell | None]

    def texts(self) -> dict[str, str]:
        """Cells as text with one precision for the row (the smallest sigma to 2 digits)."""
        sigmas = [c.sigma for c in self.cells.values() if c is not None and c.sigma]
        decimals = _decimals(sigmas)
        return {m: "-" if c is None else _cell_text(c, decimals) for m, c in self.cells.items()}


@dataclass
class PostureView:
    """Posture for the results page: Figs. 3-5 series, the 3D replay, Table 2."""

    time: np.ndarray
    euler_deg: dict[str, np.ndarray]
    replay_time: np.ndarray
    replay_matrices: np.ndarray
    report: object  # magcal.validation.ValidationReport


class Session:
    """One recording of one unit, calibrated by one or more methods."""

    def __init__(self, recording: Recording, source: str | Path | None = None,
                 overrides: dict | None = None):
        self.recording = recording
        self.source = Path(source) if source is not None else recording.source
        self.overrides = dict(overrides or {})
        self.results: dict[str, MethodResult] = {}
        self._prepared: Preparation | CalibrationRefused | None = None
        self._profiles: dict[str, dict] = {}
        self.validation = None  # the last ValidationReport of a validation recording

    @classmethod
    def open(cls, path: str | Path, overrides: dict | None = None) -> Session:
        """Load a recording file (InputError with one clear message when it is bad)."""
        return cls(load_recording(path), path, overrides)

    # -- who and what -------------------------------------------------------------------------
    @property
    def sensor(self) -> dict:
        return session_fields(self.recording.meta, self.overrides)[0]

    @property
    def subject(self) -> dict:
        return session_fields(self.recording.meta, self.overrides)[1]

    # -- calibrating --------------------------------------------------------------------------
    def run(self, methods=METHOD_IDS, *, init: str = "auto",
            sensor: SensorDescription | str | None = None,
            settings: KondoSettings | RefinedSettings | None = None,
            progress: Progress = _quiet, cancelled: Callable[[], None] = _quiet) -> Session:
        """Run each method once (the motion check and ellipsoid start are shared)."""
        infos = [method_info(m) for m in methods]
        for index, info in enumerate(infos):
            cancelled()
            progress(int(100 * index / len(infos)), f"calibrating: {info.label}")
            self.results[info.id] = self._run_one(info, init, sensor, settings)
            self._profiles.pop(info.id, None)
        progress(100, "calibrated")
        return self

    def _run_one(self, info, init, sensor, settings) -> MethodResult:
        started = time.perf_counter()
        try:
            prepared = self._preparation()
            calibration = calibrate(self.recording, info.id, init=init, sensor=sensor,
                                    settings=settings, prepared=prepared)
        except CalibrationRefused as exc:
            return MethodResult(info, refusal=str(exc), cause=exc.cause,
                                elapsed_s=time.perf_counter() - started)
        return MethodResult(info, calibration, elapsed_s=time.perf_counter() - started)

    def motion_refusal(self) -> CalibrationRefused | None:
        """Why no method can calibrate this recording (pure rest, rotation about one axis,
        the field in one plane: the motion check's message with cause and remedy), or None.
        Checked once, before any method: a refused recording gets this refusal from every
        method, so the command line, the app and its report refuse it alike."""
        try:
            self._preparation()
        except CalibrationRefused as refused:
            return refused
        return None

    def _preparation(self) -> Preparation:
        if self._prepared is None:
            try:
                self._prepared = prepare(self.recording)
            except CalibrationRefused as exc:
                self._prepared = exc
        if isinstance(self._prepared, CalibrationRefused):
            raise self._prepared
        return self._prepared

    @property
    def calibrations(self) -> dict[str, Calibration]:
        return {m: r.calibration for m, r in self.results.items() if r.calibration}

    @property
    def refusals(self) -> dict[str, str]:
        return {m: r.refusal for m, r in self.results.items() if not r.calibration}

    # -- reading the results ------------------------------------------------------------------
    def table1(self) -> list[Table1Row]:
        return table1_rows(self.calibrations)

    @property
    def motion_checks(self) -> list[dict]:
        """The recording's motion checks (CONTRACTS.md 3): computed once, the same in every
        method's checks; empty before a run or when the motion was refused outright."""
        prepared = self._prepared
        return [c.to_dict() for c in prepared.motion_checks] if isinstance(
            prepared, Preparation) else []

    def recommendation(self) -> Recommendation:
        """Which calibration to use: none when the recording's motion fails (its checks are
        shared, so no method can be preferred for them); else the best verdict; then the
        lowest heading RMSE on a validation trial when there is one; then the richer model."""
        failed_motion = [c for c in self.motion_checks if c["verdict"] == "fail"]
        if failed_motion:
            return Recommendation(None, "the recording's motion cannot give a calibration "
                                  "that keeps its promise: " + failed_motion[0]["message"])
        usable = {m: r for m, r in self.results.items()
                  if r.calibration and r.verdict != "fail"}
        if not usable:
            return Recommendation(None, "no calibration passed the quality checks: "
                                  + (self._first_remedy() or "record the motion again"))
        heading = self._validation_heading()
        best = min(usable, key=lambda m: (VERDICT_RANK[usable[m].verdict],
                                          heading.get(m, np.inf), PREFERENCE.index(m)))
        info, verdict = usable[best].info, usable[best].verdict
        if best in heading:
            why = f"the lowest heading RMSE on the validation trial ({heading[best]:.2f} deg)"
        else:
            why = f"the richest model with the best verdict ({info.summary})"
        return Recommendation(best, f"{info.label} (verdict {verdict}): {why}")

    def _validation_heading(self) -> dict[str, float]:
        report = self.validation
        if report is None or not getattr(report, "rows", None):
            return {}
        names = {fusion_label(r.info.label): m for m, r in self.results.items()}
        return {names[row.name]: row.heading_rmse_deg for row in report.rows
                if row.name in names}

    def _first_remedy(self) -> str:
        for result in self.results.values():
            for check in result.failed_checks:
                return check["message"]
            if result.refusal:
                return result.refusal
        return ""

    # -- profiles -----------------------------------------------------------------------------
    def profile(self, method: str) -> dict:
        """The profile document of one method (built once, so saving twice writes one file)."""
        method = method_info(method).id
        if method not in self._profiles:
            result = self.results.get(method)
            if result is None or result.calibration is None:
                raise CalibrationRefused(
                    result.refusal if result else f"{method_info(method).label} was not run",
                    cause=result.cause if result else "not-run")
            self._profiles[method] = build_profile(
                result.calibration, sensor=self.sensor, subject=self.subject,
                recording_path=self.source, metadata=self.recording.meta)
        return self._profiles[method]

    # -- posture and Table 2 ------------------------------------------------------------------
    def named_calibrations(self) -> dict[str, Calibration]:
        return {self.results[m].info.label: c for m, c in self.calibrations.items()}

    def validate(self, recording: Recording, **options):
        """Table 2 of a validation recording with this session's calibrations."""
        from .validation import validation_table

        self.validation = validation_table(recording, self.named_calibrations(), **options)
        return self.validation

    def posture(self, replay_hz: float = 30.0) -> PostureView:
        """Figs. 3-5 and the 3D replay of the calibration recording itself."""
        from .geometry import rotation_from_wxyz
        from .posture import fuse_vqf, reference_quaternions
        from .validation import posture_estimates, validation_table

        recording, named = self.recording, self.named_calibrations()
        report = validation_table(recording, named)
        t = recording.time - recording.time[0]
        if report.rows:  # against the reference, heading offsets removed
            euler = {"reference": report.reference_euler_deg}
            euler.update({row.name: row.euler_deg for row in report.rows})
            estimates = {}
        else:  # no reference: the posture filter's own default, rejection on
            estimates = posture_estimates(recording, named, mag_rejection=True)
            euler = {name: est.euler_deg for name, est in estimates.items()}
        quat = reference_quaternions(recording)
        if quat is None or not np.isfinite(quat[:, 0]).all():
            best = self.recommendation().method or next(iter(self.calibrations), None)
            name = fusion_label(self.results[best].info.label) if best else ""
            quat = (estimates[name].quat if name in estimates else
                    fuse_vqf(recording, self.calibrations.get(best)).quat)
        step = max(1, int(round(recording.rate_hz / replay_hz)))
        return PostureView(t, euler, t[::step], rotation_from_wxyz(quat[::step]).as_matrix(),
                           report)


def fusion_label(calibration_label: str) -> str:
    from .validation import fusion_name

    return fusion_name(calibration_label)


# -- Table 1 ------------------------------------------------------------------------------------

PAPER_KEYS = {"sensitivity", "offset", "alignment_zyz_deg"}
_ZYZ = (("psi", "\u03c8", 0), ("theta", "\u03b8", 1), ("phi", "\u03c6", 2))  # paper's order
TABLE1_SPECS = (  # (key, label, symbol, unit, index)
    [("sensitivity", f"G{a}", f"G{a}", "raw / field", i) for i, a in enumerate("xyz")]
    + [("offset", f"B{a}", f"B{a}", "raw", i) for i, a in enumerate("xyz")]
    + [("alignment_zyz_deg", name, symbol, "deg", i) for name, symbol, i in _ZYZ]
    + [("soft_iron", f"S{r}{c}", f"S{r}{c}", "raw / field", (i, j))
       for i, r in enumerate("xyz") for j, c in enumerate("xyz") if i != j]
    + [("gyro_bias_deg_s", f"gyro bias {a}", f"gyro bias {a}", "deg/s", i)
       for i, a in enumerate("xyz")]
    + [("time_offset_ms", "mag lag", "mag lag", "ms", None)]
)


def table1_rows(calibrations: dict[str, Calibration]) -> list[Table1Row]:
    """Table 1 rows in the paper's order (G, B, psi, theta, phi), then what richer models
    add (off-diagonal soft iron, gyro bias, lag) where any column estimates it; one column
    per calibration, keyed as ``calibrations``."""
    rows = [Table1Row(key, label, symbol, unit, {m: _parameter(c, key, index)
                                                 for m, c in calibrations.items()})
            for key, label, symbol, unit, index in TABLE1_SPECS]
    return [r for r in rows if r.key in PAPER_KEYS or any(c for c in r.cells.values())]


def _parameter(cal: Calibration, key: str, index) -> Cell | None:
    """A parameter and its 1-sigma, or None where the method's model fixes it."""
    sigma = cal.uncertainty
    if key == "alignment_zyz_deg" and not cal.estimates_alignment:
        return None
    if key == "soft_iron":
        if not np.any(cal.soft_iron - np.diag(np.diag(cal.soft_iron))):
            return None
        s = sigma.get("soft_iron")
        return Cell(float(cal.soft_iron[index]), None if s is None else float(np.asarray(s)[index]))
    if key == "gyro_bias_deg_s":
        if cal.gyro_bias_rad_s is None:
            return None
        s = sigma.get("gyro_bias_deg_s")
        return Cell(float(np.degrees(cal.gyro_bias_rad_s[index])),
                    None if s is None else float(s[index]))
    if key == "time_offset_ms":
        if cal.time_offset_s is None:
            return None
        s = sigma.get("time_offset_s")
        return Cell(1e3 * cal.time_offset_s, None if s is None else 1e3 * float(s))
    s = sigma.get(key)
    return Cell(float(np.asarray(getattr(cal, key))[index]),
                None if s is None else float(s[index]))


def _decimals(sigmas: list[float]) -> int | None:
    """Decimals that show the smallest sigma of a row with two significant digits."""
    positive = [s for s in sigmas if s and s > 0]
    if not positive:
        return None
    return int(np.clip(1 - np.floor(np.log10(min(positive))), 0, 6))


def _cell_text(cell: Cell, decimals: int | None) -> str:
    if decimals is None:
        return f"{cell.value:.4g}"
    text = f"{cell.value:.{decimals}f}"
    return text if cell.sigma is None else f"{text} \u00b1 {cell.sigma:.{decimals}f}"


# -- several units (a profile set, CONTRACTS.md 3 and 4) ---------------------------------------

SET_FORMAT = "magcal-profile-set"


@dataclass(frozen=True)
class UnitJob:
    """One unit of a set: its recording, where its profile goes, and the choices."""

    recording: Path
    profile: Path
    method: str
    init: str = "auto"
    sensor: str | None = None   # sensor description id or path (for --init nominal)
    overrides: tuple = ()       # (key, value) pairs the command line gave
    accept_poor: bool = False


def calibrate_unit(job: UnitJob) -> dict:
    """Calibrate one unit and write its profile; the ``set.json`` entry, never an exception
    for a bad recording or a refusal (one unit must not block the others)."""
    from .errors import MagcalError
    from .profile import write_profile

    entry = {"unit_id": None, "segment": None, "method": method_info(job.method).name,
             "recording": str(job.recording), "profile": None, "verdict": None,
             "refused": None}
    try:
        session = Session.open(job.recording, dict(job.overrides))
        entry.update(unit_id=session.sensor.get("unit_id"), segment=session.subject.get("segment"))
        result = session.run([job.method], init=job.init, sensor=job.sensor).results[
            method_info(job.method).id]
        entry["verdict"] = result.verdict
        refusal = refusal_of(result, job.accept_poor)
        if refusal:
            entry["refused"] = refusal
            return entry
        write_profile(session.profile(job.method), job.profile)
        entry["profile"] = job.profile.name
        entry["athlete_id"] = session.subject.get("athlete_id")
    except MagcalError as exc:
        entry["refused"] = str(exc)
    return entry


def refusal_of(result: MethodResult, accept_poor: bool = False) -> str:
    """Why a result must not become a profile: refused, or failed quality unless accepted."""
    if result.calibration is None:
        return result.refusal
    if result.verdict == "fail" and not accept_poor:
        return ("quality verdict fail: " + "; ".join(c["message"] for c in result.failed_checks)
                + " (--accept-poor writes it anyway)")
    return ""


def calibrate_set(jobs: list[UnitJob], set_path: Path, workers: int = 1) -> dict:
    """Calibrate every unit (in ``workers`` processes), then write ``set.json``."""
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context

    if workers > 1 and len(jobs) > 1:
        with ProcessPoolExecutor(min(workers, len(jobs)), mp_context=get_context("spawn")) as pool:
            entries = list(pool.map(calibrate_unit, jobs))
    else:
        entries = [calibrate_unit(job) for job in jobs]
    return write_set(set_path, entries)


def write_set(set_path: Path, entries: list[dict]) -> dict:
    """Write the ``set.json`` of these entries (see :func:`set_document`); returns it."""
    from .outputs import write_atomic
    from .serialise import jsonable

    doc = set_document(entries)
    write_atomic(set_path, json.dumps(jsonable(doc), indent=2) + "\n")
    return doc


def set_document(entries: list[dict]) -> dict:
    """The ``set.json`` document (CONTRACTS.md 3) of :func:`calibrate_unit`-style entries; an
    entry's ``athlete_id`` becomes the set's subject when all entries agree on one."""
    from . import __version__
    from .serialise import utc_now

    athletes = {e.pop("athlete_id", None) for e in entries} - {None}
    for entry in entries:
        entry["recording"] = Path(entry["recording"]).name
    return {"format": SET_FORMAT, "format_version": 1, "created_utc": utc_now(),
            "software": f"magcal {__version__}",
            "subject": {"athlete_id": athletes.pop()} if len(athletes) == 1 else {},
            "profiles": entries}
