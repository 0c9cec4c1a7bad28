"""Background jobs: every computation runs on a QThreadPool worker, never on the GUI thread.

A :class:`Job` wraps a plain function ``fn(*args, progress=..., cancelled=...)``; ``progress``
reports ``(percent, text)``; the function calls ``cancelled()`` between its steps, which raises
:class:`Cancelled` once the user has cancelled (numba kernels cannot be interrupted, so
cancellation is honoured between steps). Results and
errors come back through queued signals, i.e. on the GUI thread.
"""

from __future__ import annotations

import logging
import threading
import traceback
from collections.abc import Callable

from PySide6.QtCore import QObject, QRunnable, QThreadPool, Signal

from magcal.errors import MagcalError

log = logging.getLogger("magcal_studio")


class Cancelled(Exception):
    """Raised inside a job function when the user cancelled it."""


class JobSignals(QObject):
    progress = Signal(int, str)
    finished = Signal(object)   # the function's return value
    failed = Signal(str)        # a message naming the cause and the remedy
    cancelled = Signal()
    done = Signal()             # after any of the three above


class Job(QRunnable):
    def __init__(self, fn: Callable, *args, **kwargs):
        super().__init__()
        self.setAutoDelete(False)  # the caller holds it until ``done``
        self.fn, self.args, self.kwargs = fn, args, kwargs
        self.signals = JobSignals()
        self._cancel = threading.Event()

    def cancel(self) -> None:
        self._cancel.set()

    @property
    def is_cancelled(self) -> bool:
        return self._cancel.is_set()

    def _check(self) -> None:
        if self._cancel.is_set():
            raise Cancelled

    def run(self) -> None:
        try:
            result = self.fn(*self.args, progress=self.signals.progress.emit,
                             cancelled=self._check, **self.kwargs)
        except Cancelled:
            self.signals.cancelled.emit()
        except MagcalError as exc:
            self.signals.failed.emit(str(exc))
        except Exception as exc:  # noqa: BLE001 - a bug must reach the log, not kill the app
            log.error("internal error in %s:\n%s", getattr(self.fn, "__name__", self.fn),
                      traceback.format_exc())
            self.signals.failed.emit(f"internal error ({type(exc).__name__}: {exc}): please "
                                     "report it with the log (View > Log)")
        else:
            self.signals.finished.emit(result)
        self.signals.done.emit()


class JobRunner(QObject):
    """Starts jobs on the global pool and keeps them alive until they are done."""

    def __init__(self, parent: QObject | None = None):
        super().__init__(parent)
        self.pool = QThreadPool.globalInstance()
        self._jobs: set[Job] = set()

    def start(self, fn: Callable, *args, on: dict[str, Callable] | None = None,
              **kwargs) -> Job:
        """Run ``fn(*args, **kwargs)`` on the pool; ``on`` maps signal names of
        :class:`JobSignals` to slots, connected before the job starts (a quick job could
        otherwise finish before anyone listens)."""
        job = Job(fn, *args, **kwargs)
        for name, slot in (on or {}).items():
            getattr(job.signals, name).connect(slot)
        self._jobs.add(job)
        job.signals.done.connect(lambda: self._jobs.discard(job))
        self.pool.start(job)
        return job

    def busy(self) -> bool:
        return bool(self._jobs)

    def wait(self, msecs: int = 30000) -> bool:
        """Wait for running jobs (at exit); True when all ended."""
        for job in list(self._jobs):
            job.cancel()
        return self.pool.waitForDone(msecs)
