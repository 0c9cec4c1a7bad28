"""The samples a unit recorded so far, kept for live analysis (Qt-free)."""

from __future__ import annotations

import numpy as np

from magcal.device import Samples
from magcal.recording import Recording

COMPACT_BLOCKS = 256  # join the blocks of a live buffer beyond this many (cheap, bounded)


class LiveBuffer:
    """Every sample since :meth:`start`, as blocks. :meth:`snapshot` is cheap (a list of the
    blocks, which are never modified), so that joining them into a recording happens in the
    worker that analyses it (:func:`recording_of`), not on the
    GUI thread."""

    def __init__(self):
        self.start()

    def start(self) -> None:
        self._blocks: list[Samples] = []
        self.samples = 0

    def append(self, block: Samples) -> None:
        if not len(block):
            return
        self._blocks.append(block)
        self.samples += len(block)
        if len(self._blocks) > COMPACT_BLOCKS:  # every few seconds, well under a millisecond
            self._blocks = [joined(self._blocks)]

    def snapshot(self) -> list[Samples]:
        return list(self._blocks)


def joined(blocks: list[Samples]) -> Samples:
    return Samples(*(np.concatenate([getattr(b, name) for b in blocks])
                     for name in ("time", "gyr", "acc", "mag", "arrival")))


def recording_of(blocks: list[Samples], max_rate_hz: float | None = None) -> Recording:
    """The blocks of a live buffer as one recording (in the worker, not the GUI thread);
    with ``max_rate_hz``, every k-th sample only, so that the live analysis of many units
    stays cheap as their recordings grow (rotation, coverage and readiness barely change);
    a lower-rate magnetometer's field rows are strided on their own, so that some are kept."""
    if not blocks:
        empty = np.zeros((0, 3))
        return Recording(np.zeros(0), empty, empty, empty)
    samples = joined(blocks)
    if max_rate_hz and len(samples) > 2:
        keep = _strided(samples.time, max_rate_hz)
        field_rows = np.flatnonzero(np.isfinite(samples.mag).all(axis=1))
        if len(field_rows) > 2:  # a lower-rate field's rows, which the stride could all miss
            keep[field_rows[np.flatnonzero(_strided(samples.time[field_rows], max_rate_hz))]] = True
        samples = Samples(*(getattr(samples, name)[keep]
                            for name in ("time", "gyr", "acc", "mag", "arrival")))
    return samples.to_recording()


def _strided(time: np.ndarray, max_rate_hz: float) -> np.ndarray:
    """Every k-th of these samples, k so that the rate stays at most ``max_rate_hz``."""
    period = float(np.median(np.diff(time[-200:]))) if len(time) > 1 else 0.0
    step = max(1, round(1.0 / (period * max_rate_hz))) if period > 0 else 1
    return np.arange(len(time)) % step == 0
