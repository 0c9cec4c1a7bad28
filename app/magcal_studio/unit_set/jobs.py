"""The work behind the set window's jobs: plain functions over :mod:`magcal` (Qt-free, run on
the JobRunner's pool), taking ``progress`` and ``cancelled`` callbacks like
:mod:`magcal_studio.tasks`."""

from __future__ import annotations

from pathlib import Path

from magcal.calibration import Calibration
from magcal.device import Samples
from magcal.guidance import Guidance, assess

from .. import tasks
from .buffer import recording_of

#: The live analysis of a set looks at this rate at most (the final compute at the full rate).
LIVE_RATE_HZ = 50.0


def live_guidance(blocks: list[Samples], segment: str, calibration: Calibration | None,
                  progress, cancelled) -> Guidance:
    return assess(recording_of(blocks, LIVE_RATE_HZ), segment, calibration)


def live_method1(blocks: list[Samples], progress, cancelled) -> Calibration | None:
    return tasks.live_method1(recording_of(blocks, LIVE_RATE_HZ), progress, cancelled)


def compute_unit(path: str | Path, overrides: dict, progress, cancelled) -> tasks.SessionResult:
    """Every method on one unit's recording, then posture when something calibrated. Unlike
    :func:`magcal_studio.tasks.compute_session`, a unit whose methods were all refused is a
    result too (the summary shows each refusal); a file that cannot be read raises.
    ``overrides`` (unit id, segment) are the operator's assignment, which wins over the
    recording's metadata lines."""
    return tasks.calibrated_result(path, progress, cancelled, overrides)
