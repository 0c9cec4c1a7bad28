"""Several units in one session (a lab's IMU set), Qt-free: who sits where, in which order the
operator walks through the segments, which units still need motion, and exporting the set.

The desktop app's set window is a view over this module; :mod:`magcal.session` calibrates
each unit (one :class:`~magcal.session.Session` per recording) and writes ``set.json``
(CONTRACTS.md 3) with :func:`magcal.session.write_set`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from .errors import InputError
from .guidance import SEGMENTS, SIDED_SEGMENTS, Guidance
from .outputs import safe_name
from .recording import recording_stem
from .segments import column_label
from .session import VERDICT_RANK, Session, refusal_of, write_set

#: The order the operator walks through the body: proximal to distal, legs first (a lab
#: straps the pelvis and legs first), left before right.
BODY_ORDER = ("pelvis", "trunk", "thigh", "shank", "foot", "upper arm", "forearm", "hand",
              "head")
SIDE_ORDER = ("left", "right", "")
#: Where a lab typically straps its units, in the order they are handed out.
LAB_PLACEMENT = (("pelvis", ""), ("thigh", "left"), ("thigh", "right"), ("shank", "left"),
                 ("shank", "right"), ("foot", "left"), ("foot", "right"), ("trunk", ""),
                 ("upper arm", "left"), ("upper arm", "right"), ("forearm", "left"),
                 ("forearm", "right"), ("hand", "left"), ("hand", "right"), ("head", ""))


@dataclass
class SetMember:
    """One unit of the set: its id, the segment it is strapped to, and its port."""

    unit_id: str
    segment: str
    side: str = ""
    port: str = ""

    def __post_init__(self):
        if self.segment not in SEGMENTS:
            raise ValueError(f"unknown segment {self.segment!r}: one of {', '.join(SEGMENTS)}")
        if self.segment not in SIDED_SEGMENTS:
            self.side = ""

    @property
    def segment_label(self) -> str:
        """``left thigh``; axial segments have no side (CONTRACTS.md 2's ``segment``)."""
        return f"{self.side} {self.segment}" if self.side else self.segment

    @property
    def body(self) -> str:
        """The segment by OpenSim's body name (``femur_l``; :func:`magcal.segments.
        column_label`): what recordings and ``set.json`` name it, for OpenSense."""
        return column_label(self.segment_label)


def default_members(count: int, unit_ids: list[str] | None = None) -> list[SetMember]:
    """``count`` units placed as a lab typically does (pelvis, thighs, shanks, feet, trunk,
    arms, head; more than 15 units repeat the placement)."""
    ids = unit_ids or [f"SIM-{i:04d}" for i in range(1, count + 1)]
    return [SetMember(ids[i], *LAB_PLACEMENT[i % len(LAB_PLACEMENT)]) for i in range(count)]


def duplicate_segments(members: list[SetMember]) -> list[str]:
    """Segment labels given to more than one unit (usually a slip when assigning)."""
    labels = [m.segment_label for m in members]
    return sorted({label for label in labels if labels.count(label) > 1})


def segment_walk(members: list[SetMember]) -> list[int]:
    """Indices of ``members`` in the order the operator guides the motion (:data:`BODY_ORDER`,
    left before right, then as listed)."""
    def key(index: int):
        member = members[index]
        return BODY_ORDER.index(member.segment), SIDE_ORDER.index(member.side), index
    return sorted(range(len(members)), key=key)


def needs_motion(members: list[SetMember], guidance: dict[int, Guidance | None],
                 gone: set[int] = frozenset()) -> list[int]:
    """Units (indices, in walk order) whose motion is not yet enough; units in ``gone``
    (disconnected) are left out, since moving them adds nothing."""
    return [i for i in segment_walk(members)
            if i not in gone and not (guidance.get(i) and guidance[i].ready)]


def next_instruction(members: list[SetMember], guidance: dict[int, Guidance | None],
                     gone: set[int] = frozenset()) -> str:
    """What the operator asks for next: the first unit in walk order that needs motion and
    what it is missing, or that every unit is ready."""
    waiting = needs_motion(members, guidance, gone)
    if not waiting:
        return ("Every unit has enough motion: stop and compute all." if len(gone) < len(members)
                else "No unit is streaming: check the cables, then connect all again.")
    first = members[waiting[0]]
    advice = guidance.get(waiting[0])
    hint = advice.hint if advice else "Start moving it."
    others = len(waiting) - 1
    more = f" ({others} more unit{'s' if others != 1 else ''} after it)" if others else ""
    return f"{first.segment_label.capitalize()} ({first.unit_id}): {hint}{more}"


def readiness_summary(members: list[SetMember], guidance: dict[int, Guidance | None],
                      gone: set[int] = frozenset()) -> str:
    ready = sum(1 for i in range(len(members)) if guidance.get(i) and guidance[i].ready
                and i not in gone)
    text = f"{ready} of {len(members)} units ready"
    return text + (f", {len(gone)} disconnected" if gone else "")


# -- results and export --------------------------------------------------------------------------

@dataclass
class UnitOutcome:
    """One unit after compute: its session (None when the recording could not be used) or the
    reason nothing was calibrated."""

    member: SetMember
    recording: Path | None
    session: Session | None = None
    refusal: str = ""

    @property
    def method(self) -> str | None:
        """The recommended method id (None when nothing can be recommended)."""
        return self.session.recommendation().method if self.session else None

    @property
    def shown_result(self):
        """The result the summary shows: the recommended one, else the best-graded one."""
        if not self.session or not self.session.results:
            return None
        rank = {**VERDICT_RANK, "refused": len(VERDICT_RANK)}
        method = self.method or min(self.session.results,
                                    key=lambda m: rank[self.session.results[m].verdict])
        return self.session.results[method]

    @property
    def verdict(self) -> str:
        """``pass``/``warn``/``fail`` of the shown result, or ``refused``."""
        result = self.shown_result
        return result.verdict if result else "refused"

    @property
    def residual_percent(self) -> float | None:
        result = self.shown_result
        if not result or not result.calibration:
            return None
        return 100.0 * float(result.calibration.quality["residual_rms"])

    @property
    def cause(self) -> str:
        """Why this unit gets no profile, or ''."""
        if self.refusal:
            return self.refusal
        result = self.shown_result
        if result is None:
            return "nothing was calibrated"
        if self.method is None:
            return self.session.recommendation().reason
        return refusal_of(result)


def set_entries(outcomes: list[UnitOutcome], profile_names: dict[int, str],
                athlete_id: str = "") -> list[dict]:
    """The ``set.json`` entries; ``profile_names`` maps an outcome's index to its written
    profile (relative to set.json)."""
    entries = []
    for index, outcome in enumerate(outcomes):
        result = outcome.shown_result
        method = result.info.name if result else None
        entries.append({
            "unit_id": outcome.member.unit_id, "segment": outcome.member.body,
            "method": method, "recording": str(outcome.recording or ""),
            "profile": profile_names.get(index), "verdict": result.verdict if result else None,
            "refused": None if index in profile_names else (outcome.cause or "not exported"),
            "athlete_id": athlete_id or None})
    return entries


def export_set(outcomes: list[UnitOutcome], folder: Path, athlete_id: str = "",
               library_root: Path | None = None, to_library: bool = False) -> dict:
    """Write each exportable unit's recommended profile and ``set.json`` into ``folder``
    (profiles named ``<recording stem>.json``, as ``magcal calibrate ... -o DIR``); with
    ``to_library`` the profiles go to the profile library instead (per unit and date) and
    ``set.json`` points to them there. Units without a profile are listed with their cause.
    Nothing is written when the folder cannot be (InputError, found first)."""
    from .library import save_to_library
    from .outputs import check_writable
    from .profile import write_profile

    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot make the folder {folder} ({exc.strerror or exc}): choose "
                         "another folder for the set") from None
    set_path = check_writable(folder / "set.json", "profile set")
    names: dict[int, str] = {}
    for index, outcome in enumerate(outcomes):
        if outcome.cause:
            continue
        doc = outcome.session.profile(outcome.method)
        if to_library:
            path = save_to_library(doc, library_root)
        else:
            stem = safe_name(recording_stem(outcome.recording) if outcome.recording
                             else outcome.member.unit_id)
            path = write_profile(doc, folder / f"{stem}.json")
        names[index] = _relative(path, folder)
    return write_set(set_path, set_entries(outcomes, names, athlete_id))


def library_set_folder(athlete_id: str, stamp: str, root: Path | None = None) -> Path:
    """Where the app keeps a set exported to the library: ``<data dir>/sets/<stamp>_<athlete>``."""
    from .library import data_dir

    return (root or data_dir() / "sets") / f"{stamp}_{safe_name(athlete_id or 'athlete')}"


def _relative(path: Path, folder: Path) -> str:
    import os

    return Path(os.path.relpath(Path(path).resolve(), Path(folder).resolve())).as_posix()


def read_set(path: Path) -> dict:
    """A ``set.json`` with its profile paths resolved (``profile_path`` per entry, None when
    refused)."""
    path = Path(path)
    doc = json.loads(path.read_text(encoding="utf-8"))
    for entry in doc.get("profiles", []):
        entry["profile_path"] = (path.parent / entry["profile"]).resolve() \
            if entry.get("profile") else None
    return doc
